"""``AnnotateConfig``: every setting of ``prefdata annotate``, kept apart from the server so that the
command line builds its options from it without importing the server (and MuJoCo's renderer)."""

from __future__ import annotations

from dataclasses import dataclass

from prefdata.annotate.answers import check_annotator_name
from prefdata.common.errors import PrefDataError


@dataclass
class AnnotateConfig:
    """Everything ``prefdata annotate`` needs."""

    dataset: str
    """The dataset whose queries are labelled (any file of our format with physics in its pool)."""
    annotator: str
    """The person's name; their answers go to DATASET.annotations/NAME.jsonl."""
    host: str = "127.0.0.1"
    """Address to listen on; the default is reachable from this machine only."""
    port: int = 8765
    """TCP port; 0 picks a free one."""
    subset: str | None = None
    """'K/N': label only the queries q with q % N == K - 1 (to share the queries among N people)."""
    width: int = 160
    """Clip width in pixels (shown twice as large)."""
    height: int = 120
    """Clip height in pixels."""
    fps: float = 20.0
    """Playback speed of the clips, in steps per second."""
    ahead: int = 100
    """Queries rendered ahead of the one on screen (about 6 s of CPU rendering each with osmesa)."""
    token: str | None = None
    """The URL token; random (128 bits) unless given."""
    swap_sides: bool = False
    """Show the second segment on the left for about half the queries (fixed per annotator and
    query), against a bias for one side; answers are stored for the segments, not the screen."""

    def __post_init__(self) -> None:
        check_annotator_name(self.annotator)
        if not 0 <= self.port <= 65535:
            raise PrefDataError(f"port must lie in 0..65535, got {self.port}")
        if self.width < 16 or self.height < 16 or self.width > 1024 or self.height > 1024:
            raise PrefDataError(f"clip size {self.width}x{self.height} must lie within 16..1024 pixels")
        if not 0 < self.fps <= 240:
            raise PrefDataError(f"fps must lie in (0, 240], got {self.fps}")
        if self.ahead < 0:
            raise PrefDataError(f"ahead must be >= 0, got {self.ahead}")
        if self.token is not None and (len(self.token) < 16 or not self.token.replace("-", "").replace("_", "").isalnum()):
            raise PrefDataError("token must be at least 16 letters, digits, '-' or '_'")
