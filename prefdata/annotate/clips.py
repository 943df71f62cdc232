"""Clips of segments, rendered ahead in a background thread and cached on disk.

A clip is one JPEG frame strip per segment (``render.frame_strip``). Its cache file is named by a
hash of the segment's physics rows, its episode's seed and the picture settings, so a clip is rendered once per
content, whichever dataset or server asks again, and a regenerated dataset never shows stale clips.
One worker thread owns the only OpenGL context; the server tells it which segments come next
(``plan``) and asks for the one on screen (``clip``), which jumps the queue.
"""

from __future__ import annotations

import hashlib
import os
import threading
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from prefdata.annotate.render import FrameRenderer, Scene, frame_strip
from prefdata.common.atomic import atomic_path
from prefdata.common.errors import PrefDataError

_CLIP_VERSION = "1"


class ClipWorker:
    """Renders segment clips in one background thread.

    physics: (S, P) float64 pool physics; steps: (M, H) int64 pool step indices of every segment;
    seeds: (M,) int64 the simulator seed of each segment's episode.
    """

    def __init__(self, scene: Scene, physics: np.ndarray, steps: np.ndarray, seeds: np.ndarray,
                 cache_dir: str | os.PathLike, width: int = 160, height: int = 120):
        self.scene = scene
        self.physics = physics
        self.steps = steps
        self.seeds = np.asarray(seeds, dtype=np.int64)
        self.cache_dir = Path(cache_dir)
        self.width, self.height = width, height
        self._cond = threading.Condition()
        self._urgent: list[int] = []
        self._plan: list[int] = []
        self._stop = False
        self.error: PrefDataError | None = None
        self.rendered = 0
        self._thread = threading.Thread(target=self._run, name="clip-renderer", daemon=True)

    # -- paths
    def key(self, seg: int) -> str:
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.physics[self.steps[seg]]).tobytes())
        h.update(f"{_CLIP_VERSION}|{self.scene.domain}|{self.scene.env}|{self.scene.camera}|"
                 f"{self.width}x{self.height}|{self.seeds[seg]}".encode())
        return h.hexdigest()[:32]

    def path(self, seg: int) -> Path:
        return self.cache_dir / f"{self.key(seg)}.jpg"

    def cached(self, seg: int) -> bool:
        return self.path(seg).exists()

    # -- control
    def start(self) -> ClipWorker:
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._thread.join(timeout=30)

    def plan(self, segs: Sequence[int]) -> None:
        """Render these segments next, in this order (replaces the previous plan)."""
        with self._cond:
            self._plan = [int(s) for s in segs]
            self._cond.notify_all()

    def clip(self, seg: int, timeout: float = 120.0) -> Path:
        """The cached clip of a segment, rendering it first (ahead of the plan) if needed."""
        path = self.path(seg)
        if path.exists():
            return path
        with self._cond:
            self._urgent.append(int(seg))
            self._cond.notify_all()
            done = self._cond.wait_for(lambda: path.exists() or self.error is not None or self._stop, timeout)
        if self.error is not None:
            raise self.error
        if not done or not path.exists():
            raise PrefDataError(f"rendering segment {seg} took more than {timeout:.0f} s")
        return path

    # -- the thread
    def _next(self) -> int | None:
        for queue in (self._urgent, self._plan):
            while queue:
                seg = queue[0]
                if not self.cached(seg):
                    return seg
                queue.pop(0)
        return None

    def _run(self) -> None:
        try:
            renderer = FrameRenderer(self.scene, self.width, self.height)
        except PrefDataError as e:
            with self._cond:
                self.error = e
                self._cond.notify_all()
            return
        try:
            while True:
                with self._cond:
                    self._cond.wait_for(lambda: self._stop or self._next() is not None)
                    if self._stop:
                        return
                    seg = self._next()
                    assert seg is not None, "wait_for returned on a pending clip, under the same lock"
                data = frame_strip(renderer.frames(self.physics[self.steps[seg]], int(self.seeds[seg])))
                self._write(self.path(seg), data)
                with self._cond:
                    self.rendered += 1
                    self._cond.notify_all()
        except Exception as e:  # a failure in the thread must reach the page, not vanish
            with self._cond:
                self.error = PrefDataError(f"rendering failed: {e}")
                self._cond.notify_all()
        finally:
            renderer.close()

    @staticmethod
    def _write(path: Path, data: bytes) -> None:
        with atomic_path(path, force=True) as tmp:
            tmp.write_bytes(data)
