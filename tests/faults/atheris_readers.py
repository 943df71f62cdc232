"""A coverage-guided fuzz target (atheris, libFuzzer) for one reader: the input bytes stand in for the
target's base file (``tests/faults/fuzz.py``) and are read as a user's command reads them, in this
process (libFuzzer needs the coverage); ``PrefDataError`` is the expected refusal, anything else is
a finding that libFuzzer reports and writes as ``crash-*``. Where atheris installs (``pip install
atheris``; Linux, CPython 3.11 here)::

    python tests/faults/atheris_readers.py prefdata -seed=1 -atheris_runs=20000 -timeout=20 -rss_limit_mb=3072 \\
        tests/faults/corpus-prefdata

The seed corpus folder may be empty; libFuzzer adds the inputs that reach new code to it.
"""

from __future__ import annotations

import os
import sys
import tempfile
import warnings
from pathlib import Path

import atheris

sys.path.insert(0, str(Path(__file__).parent))

with atheris.instrument_imports(include=["prefdata"]):  # every module a reader goes through
    from prefdata.common.errors import PrefDataError
import fuzz  # noqa: E402


def main() -> None:
    if len(sys.argv) < 2 or sys.argv[1] not in fuzz.TARGETS:
        sys.exit(f"usage: atheris_readers.py TARGET [libFuzzer options] [CORPUS]; TARGET one of {', '.join(fuzz.TARGETS)}")
    target = sys.argv.pop(1)
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    warnings.simplefilter("ignore")
    base, sources = fuzz.build_base(target, Path(tempfile.mkdtemp(prefix="prefdata-atheris-")))
    seed = base.read_bytes()
    folders = [Path(a) for a in sys.argv[1:] if not a.startswith("-") and Path(a).is_dir()]
    for folder in folders:  # the unmutated file is the first input of an empty corpus
        if not any(folder.iterdir()):
            (folder / f"base-{target}").write_bytes(seed)

    def one_input(data: bytes) -> None:
        base.write_bytes(data or seed)
        try:
            fuzz.read_as_a_user(target, sources)
        except PrefDataError:
            pass

    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
