"""Fuzzed inputs for every reader: mutated copies of small valid files, each read as a user's command
reads it, in a forked child with a time and memory limit. An outcome is one of

- ``valid``: the file was read whole (a mutation the format cannot see, or one that changed nothing);
- ``refused``: ``PrefDataError``, the one-line refusal the CLI prints (exit 1 or 2);
- a **finding**: any other exception (a traceback), a crash (the child killed by a signal), a hang
  (past ``--timeout`` seconds), or an allocation past ``--memory`` MiB (``MemoryError``).

Targets (a base file built here from the test builders, and what is done with each mutant):

- ``prefdata``: our HDF5 file; ``prefdata validate``'s checks, then ``prefdata.load`` with ``info``'s
  summary, the pool, held-out episodes, pair table and a few pairs' arrays;
- ``d4rl``, ``ipl``, ``imitation``, ``minari``: the file ``prefdata.importers.load`` opens alone,
  converted and then read as above;
- ``pt``, ``uni-rlhf``: their label file (a pickle) beside an intact D4RL file, imported.

Mutations (seeded by ``(seed, target, i)``, so a finding is replayed from its number): flipped bits,
an overwritten run of random bytes, a run of zeros or 0xff, a truncation, inserted bytes, a
duplicated block; one to three of them per mutant.

Long version (docs/reliability.md)::

    python tests/faults/fuzz.py --n 2000 --seed 0 --out runs/fuzz

Every finding's input is written under ``--out`` (``TARGET-i.bin``) with a line in
``findings.jsonl``; a fixed finding's input goes to ``tests/faults/corpus/`` as a regression test
(``tests/faults/test_fuzz.py``), named ``TARGET-SEED-I.bin``: what the mutant was made from.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import signal
import sys
import tempfile
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

TARGETS = ("prefdata", "d4rl", "ipl", "imitation", "minari", "pt", "uni-rlhf")
OUTCOMES = ("valid", "refused", "traceback", "crash", "hang", "memory")
FINDINGS = ("traceback", "crash", "hang", "memory")


# --- the base files -------------------------------------------------------------------------------

def build_base(target: str, folder: Path) -> tuple[Path, list[str]]:
    """A small valid input of ``target`` in ``folder``: (the file to mutate, the sources to read)."""
    from tests import import_builders as b

    folder.mkdir(parents=True, exist_ok=True)
    if target == "prefdata":
        from tests.conftest import make_dataset

        path = make_dataset(folder / "small.h5", n=40, episodes=4, heldout=2, episode_length=30)
        return Path(path), [str(path)]
    d4rl = b.write_d4rl(folder / "d4rl.hdf5", b.d4rl_arrays([30, 25, 40], [False, True, False]))
    if target == "d4rl":
        return d4rl, [str(d4rl)]
    if target == "ipl":
        path = folder / "ipl.npz"
        b.write_ipl(path, n=6, L=5)
        return path, [str(path)]
    if target == "imitation":
        path = folder / "imitation.pkl"
        b.write_imitation(path, n=4, T=5)
        return path, [str(path)]
    if target == "pt":
        labels = b.write_pt(folder / "human_label" / "env-v2", [0, 3, 40, 60], [10, 50, 70, 5], [1, 0, -1, 1])
        return labels / "label_human", [str(labels), str(d4rl)]
    if target == "uni-rlhf":
        labels = b.write_unirlhf(folder / "unirlhf", "human_label", [0, 3, 40], [10, 50, 70], [1, 0, 1], L=8,
                                 uuid="aaaa")
        return next(labels.glob("human_label_*")), [str(labels), str(d4rl)]
    if target == "minari":
        os.environ["MINARI_DATASETS_PATH"] = str(folder / "minari")
        import warnings

        import minari
        from gymnasium import spaces

        buffers = b.minari_episodes([12, 9, 15])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            minari.create_dataset_from_buffers("fuzz/box-v0", buffers,
                                               observation_space=spaces.Box(-np.inf, np.inf, (3,), np.float32),
                                               action_space=spaces.Box(-1, 1, (2,), np.float32))
        data = next((folder / "minari").rglob("main_data.hdf5"))
        return data, [str(data.parent.parent)]
    raise ValueError(f"unknown target {target!r}")


# --- mutations ------------------------------------------------------------------------------------

def mutate(data: bytes, rng: np.random.Generator) -> bytes:
    """One to three random damages of ``data``."""
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 4))):
        n = len(b)
        if n == 0:
            break
        kind = int(rng.integers(0, 7))
        at = int(rng.integers(0, n))
        if kind == 0:  # flipped bits
            for _ in range(int(rng.integers(1, 9))):
                i = int(rng.integers(0, n))
                b[i] ^= 1 << int(rng.integers(0, 8))
        elif kind == 1:  # an overwritten run of random bytes
            run = int(rng.integers(1, 65))
            b[at:at + run] = rng.integers(0, 256, min(run, n - at), dtype=np.uint8).tobytes()
        elif kind == 2:  # zeros or 0xff
            run = int(rng.integers(1, 257))
            b[at:at + run] = bytes([0 if rng.random() < 0.5 else 255]) * min(run, n - at)
        elif kind == 3:  # cut short
            del b[at:]
        elif kind == 4:  # inserted bytes
            b[at:at] = rng.integers(0, 256, int(rng.integers(1, 33)), dtype=np.uint8).tobytes()
        elif kind == 5:  # a duplicated block
            run = int(rng.integers(1, 513))
            b[at:at] = b[max(0, at - run):at]
        else:  # one byte set to a boundary value (lengths and counts)
            b[at] = int(rng.choice([0, 1, 0x7F, 0x80, 0xFE, 0xFF]))
    return bytes(b)


# --- reading a mutant -----------------------------------------------------------------------------

def read_as_a_user(target: str, sources: list[str]) -> None:
    """What the commands do with such a file; raises what they would."""
    import prefdata.importers as importers
    from prefdata.info import summarize
    from prefdata.validate import is_error, validate

    if target == "prefdata":
        problems = [p for p in validate(sources[0]) if is_error(p)]
        if problems:  # validate says the file is bad: a refusal, as `prefdata validate` exits 1
            from prefdata.common.errors import PrefDataError

            raise PrefDataError(problems[0])
    if target in ("pt", "uni-rlhf"):
        ds_path = Path(tempfile.mkdtemp()) / "imported.h5"
        from prefdata.importers import ImportConfig

        config = ImportConfig(query_length=8, heldout_fraction=0.0) if target == "pt" else None
        importers.import_dataset(target, sources, ds_path, config)
        sources = [str(ds_path)]
    with importers.load(sources[0]) as ds:
        summarize(ds)
        _ = ds.pool.obs.sum(), ds.table.label.sum()
        if ds.attrs.get("n_heldout_episodes"):
            _ = ds.heldout.obs.sum()
        if len(ds.table):
            ds.pair_arrays(np.arange(min(3, len(ds.table))))


def run_one(target: str, sources: list[str], timeout: float, memory_mib: int) -> tuple[str, str]:
    """(outcome, detail) of reading ``sources`` in a forked child."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: limits, read, report, exit without cleanup handlers
        os.close(r)
        outcome, detail = "valid", ""
        try:
            # the limit is on top of what the process already maps (a test process has torch mapped)
            mapped = int(Path("/proc/self/statm").read_text().split()[0]) * os.sysconf("SC_PAGE_SIZE")
            resource.setrlimit(resource.RLIMIT_AS, (mapped + (memory_mib << 20),) * 2)
            warnings.simplefilter("ignore")  # a mutated value past float32's range warns as it is cast
            signal.alarm(int(timeout))
            from prefdata.common.errors import PrefDataError

            try:
                read_as_a_user(target, sources)
            except PrefDataError as e:
                outcome, detail = "refused", str(e).splitlines()[0][:300] if str(e) else ""
            except MemoryError:
                outcome, detail = "memory", traceback.format_exc(limit=-3)[-1500:]
            except Exception as e:  # noqa: BLE001 - every other exception is the finding
                outcome = "traceback"
                frames = traceback.extract_tb(e.__traceback__)
                ours = [f for f in frames if "/prefdata/" in f.filename or "/reward_learning/" in f.filename]
                where = f" at {Path(ours[-1].filename).name}:{ours[-1].lineno} {ours[-1].name}" if ours else ""
                detail = f"{type(e).__name__}: {str(e)[:300]}{where}\n" + "".join(traceback.format_list(frames[-4:]))
        except BaseException as e:  # noqa: BLE001
            outcome, detail = "traceback", f"{type(e).__name__}: {e}"
        os.write(w, json.dumps([outcome, detail]).encode()[:60000])
        os._exit(0)
    os.close(w)
    chunks = []
    while True:
        chunk = os.read(r, 65536)
        if not chunk:
            break
        chunks.append(chunk)
    os.close(r)
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        return ("hang", f"no answer in {timeout:.0f} s") if sig == signal.SIGALRM else ("crash", signal.Signals(sig).name)
    try:
        outcome, detail = json.loads(b"".join(chunks))
    except ValueError:
        return "crash", f"the child exited ({status}) without an answer"
    if outcome == "refused" and ("MemoryError" in detail or "Unable to allocate" in detail):
        outcome = "memory"  # a refusal only because the limit stopped an allocation a shape asked for
    return outcome, detail


def campaign(targets, n: int, seed: int, out: Path | None, timeout: float = 20, memory_mib: int = 3072,
             progress: bool = True) -> dict:
    """Fuzz each target with ``n`` mutants; returns {target: {outcome: count, "findings": [...]}}."""
    work = Path(tempfile.mkdtemp(prefix="prefdata-fuzz-"))
    report: dict = {}
    try:
        for target in targets:
            base, sources = build_base(target, work / f"base-{target}")
            data = base.read_bytes()
            outcome, detail = run_one(target, sources, timeout, memory_mib)
            if outcome != "valid":  # the campaign means nothing unless the unmutated file is read whole
                raise RuntimeError(f"{target}: the base file is not read whole ({outcome}: {detail})")
            counts = dict.fromkeys(OUTCOMES, 0)
            findings = []
            t0 = time.perf_counter()
            for i in range(n):
                rng = np.random.default_rng([seed, TARGETS.index(target), i])
                mutant = mutate(data, rng)
                base.write_bytes(mutant)
                outcome, detail = run_one(target, sources, timeout, memory_mib)
                counts[outcome] += 1
                if outcome in FINDINGS:
                    findings.append({"target": target, "i": i, "seed": seed, "outcome": outcome, "detail": detail})
                    if out is not None:
                        out.mkdir(parents=True, exist_ok=True)
                        (out / f"{target}-{i}.bin").write_bytes(mutant)
                        with open(out / "findings.jsonl", "a") as f:
                            f.write(json.dumps(findings[-1]) + "\n")
                if progress and (i + 1) % 100 == 0:
                    print(f"{target}: {i + 1}/{n} {counts}", file=sys.stderr, flush=True)
            base.write_bytes(data)
            report[target] = {**counts, "executions": n, "seconds": round(time.perf_counter() - t0, 1),
                              "findings": findings}
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return report


def signature(finding: dict) -> str:
    """A finding's kind: its target, outcome and first line (exception and where it was raised)."""
    first = finding["detail"].splitlines()[0] if finding["detail"] else ""
    exc, _, rest = first.partition(":")
    where = rest.rpartition(" at ")[2] if " at " in rest else ""
    return f"{finding['target']}|{finding['outcome']}|{exc}|{where}"


def keep_smallest(report: dict, out: Path, corpus: Path) -> None:
    """The smallest input of each kind of finding, as ``TARGET-SEED-I.bin`` in ``corpus``."""
    best: dict[str, tuple[int, Path, dict]] = {}
    for r in report.values():
        for f in r["findings"]:
            path = out / f"{f['target']}-{f['i']}.bin"
            key = signature(f)
            if key not in best or path.stat().st_size < best[key][0]:
                best[key] = (path.stat().st_size, path, f)
    corpus.mkdir(parents=True, exist_ok=True)
    for _, path, f in best.values():
        shutil.copyfile(path, corpus / f"{f['target']}-{f['seed']}-{f['i']}.bin")


def replay(target: str, mutant: bytes, folder: Path, timeout: float = 20, memory_mib: int = 3072) -> tuple[str, str]:
    """Read one stored input of ``target`` as the campaign did (its base built in ``folder``)."""
    base, sources = build_base(target, folder)
    base.write_bytes(mutant)
    return run_one(target, sources, timeout, memory_mib)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="Fuzz every reader with mutated copies of small valid files.")
    p.add_argument("--target", action="append", choices=TARGETS, help="a target (repeatable; default: all)")
    p.add_argument("--n", type=int, default=200, help="mutants per target")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="folder for the findings' inputs and findings.jsonl")
    p.add_argument("--timeout", type=float, default=20, help="seconds a read may take before it is a hang")
    p.add_argument("--memory", type=int, default=3072, help="MiB a read may allocate")
    p.add_argument("--corpus", type=Path, default=None,
                   help="copy the smallest input of each kind of finding (target, exception, where) here")
    args = p.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    report = campaign(args.target or TARGETS, args.n, args.seed, args.out, args.timeout, args.memory)
    if args.corpus is not None and args.out is not None:
        keep_smallest(report, args.out, args.corpus)
    for target, r in report.items():
        print(f"{target:10s} executions {r['executions']:5d}  " + "  ".join(f"{k} {r[k]}" for k in OUTCOMES)
              + f"  ({r['seconds']} s)")
        for f in r["findings"][:20]:
            print(f"    #{f['i']} {f['outcome']}: {f['detail'].splitlines()[0] if f['detail'] else ''}")
    return 1 if any(r["findings"] for r in report.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
