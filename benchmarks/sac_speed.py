"""SAC update speed: the project's agent (prefdata.rl.agent) beside the agent of a baseline commit
and Stable-Baselines3's SAC, plus the project's IQL update (prefdata.rl.iql), in one process, one
thread, interleaved, with the machine's sgemm rate measured in the same run; optionally the
end-to-end ``prefdata train-policy`` rate of both commits.

    python benchmarks/sac_speed.py [--baseline REV] [--shapes 128x128,256x256] [--updates 300]
                                   [--repeats 5] [--no-sb3] [--train-policy STEPS] [--json]
                                   [--peers .peers/bin/python [--core 0] [--pinned-only]]

With ``--peers``, every contestant also runs in a process of its own pinned to one core
(``taskset``), blocks alternating among them: SB3's JAX port sbx (one update a call, and all of a
block's updates in one jitted call), SB3, ours and our IQL update; it prints ours / sbx and ours /
SB3. The peers live in a side environment, never in the toolkit's (XLA also uses the second core
when unpinned, so compare pinned)::

    python3 -m venv .peers && .peers/bin/pip install torch==2.13.0 sbx-rl==0.28.0

The baseline is read from git (``git show REV:prefdata/sac.py``; default: the commit before the fast
agent landed), so the comparison is always against the code as it was, not a copy of it.
Stable-Baselines3 is optional (``pip install stable-baselines3``; never a dependency of the toolkit).
FLOPs per update are counted by torch's FlopCounterMode on each agent's own update (forward and
backward matrix products), so each share of sgemm is that agent's own arithmetic over its own time.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from prefdata.common.machine import cpu_name  # noqa: E402

BASELINE_REV = "27a4ff3"
OBS_DIM, ACT_DIM = 24, 6  # walker-walk


def sgemm_rate(seconds: float = 1.0) -> float:
    """GFLOP/s of a (12800 x 256) @ (256 x 256) float32 product, one thread."""
    a, b = torch.randn(12800, 256), torch.randn(256, 256)
    out = torch.empty(12800, 256)
    for _ in range(5):
        torch.mm(a, b, out=out)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        torch.mm(a, b, out=out)
        n += 1
    return 2 * 12800 * 256 * 256 * n / (time.perf_counter() - start) / 1e9


def load_baseline(rev: str):
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:prefdata/sac.py"], capture_output=True, text=True,
                         check=True).stdout
    path = Path(tempfile.mkdtemp()) / "sac_baseline.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("sac_baseline", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["sac_baseline"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def filled(buffer_cls, n=20_000, seed=0):
    rng = np.random.default_rng(seed)
    buf = buffer_cls(n, OBS_DIM, ACT_DIM)
    for _ in range(n):
        buf.add(rng.standard_normal(OBS_DIM), rng.uniform(-1, 1, ACT_DIM), rng.standard_normal(),
                rng.standard_normal(OBS_DIM), False)
    return buf


class Contestant:
    """An agent and its buffer: ``run(n)`` takes n updates (sampling included), returns seconds."""

    def __init__(self, name, agent, buf, batch):
        self.name, self.agent, self.buf, self.batch = name, agent, buf, batch
        self.rng = np.random.default_rng(1)
        self.times: list[float] = []

    def run(self, n: int) -> float:
        start = time.perf_counter()
        for _ in range(n):
            self.agent.update(self.buf.sample(self.batch, self.rng))
        return time.perf_counter() - start

    def flops(self) -> float:
        from torch.utils.flop_counter import FlopCounterMode

        batch = self.buf.sample(self.batch, self.rng)
        with FlopCounterMode(display=False) as counter:
            self.agent.update(batch)
        return float(counter.get_total_flops())


class SB3Contestant(Contestant):
    def __init__(self, hidden, batch):
        import gymnasium as gym
        from stable_baselines3 import SAC
        from stable_baselines3.common.logger import configure

        class Dummy(gym.Env):
            observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
            action_space = gym.spaces.Box(-1, 1, (ACT_DIM,), np.float32)

        model = SAC("MlpPolicy", Dummy(), batch_size=batch, learning_starts=0, buffer_size=20_000, device="cpu",
                    policy_kwargs={"net_arch": list(hidden)}, seed=0)
        model.set_logger(configure(None, []))
        rng = np.random.default_rng(0)
        for _ in range(20_000):
            model.replay_buffer.add(rng.standard_normal((1, OBS_DIM)), rng.standard_normal((1, OBS_DIM)),
                                    rng.uniform(-1, 1, (1, ACT_DIM)), rng.standard_normal(1), np.zeros(1), [{}])
        super().__init__("stable-baselines3 SAC", model, None, batch)

    def run(self, n: int) -> float:
        start = time.perf_counter()
        self.agent.train(gradient_steps=n, batch_size=self.batch)
        return time.perf_counter() - start

    def flops(self) -> float:
        return float("nan")


def bench_shape(hidden, batch, args, baseline) -> dict:
    from prefdata.rl.agent import SACAgent, SACConfig
    from prefdata.rl.buffer import ReplayBuffer

    ours = Contestant("ours (prefdata.rl)", SACAgent(OBS_DIM, ACT_DIM, SACConfig(hidden=hidden, batch_size=batch)),
                      filled(ReplayBuffer), batch)
    base_cfg = baseline.SACConfig(hidden=hidden, batch_size=batch)
    base = Contestant(f"baseline {args.baseline}", baseline.SACAgent(OBS_DIM, ACT_DIM, base_cfg),
                      filled(baseline.ReplayBuffer), batch)
    from prefdata.rl.iql import IQLAgent, IQLConfig

    iql = Contestant("IQL (prefdata.rl.iql)", IQLAgent(OBS_DIM, ACT_DIM, IQLConfig(hidden=hidden, batch_size=batch)),
                     filled(ReplayBuffer), batch)
    contestants = [base, ours, iql]
    if not args.no_sb3:
        try:
            contestants.append(SB3Contestant(hidden, batch))
        except ImportError:
            print("  (stable-baselines3 not installed: pip install stable-baselines3)")
    for c in contestants:
        c.run(20)  # warm-up
    sgemm = []
    for _ in range(args.repeats):
        sgemm.append(sgemm_rate(0.5))
        for c in contestants:
            c.times.append(c.run(args.updates))
    peak = statistics.median(sgemm)
    rows = {}
    for c in contestants:
        rate = args.updates / statistics.median(c.times)
        flops = c.flops()
        rows[c.name] = {"updates_per_s": rate, "gflop_per_update": flops / 1e9,
                        "share_of_sgemm": flops * rate / 1e9 / peak if flops == flops else None}
    return {"hidden": list(hidden), "batch": batch, "sgemm_gflops": peak, "rows": rows}


PEERS = ("ours", "ours-compiled", "ours-iql", "ours-iql-compiled", "sbx", "sbx-fused", "sb3")
"""The pinned contestants, each a ``benchmarks/update_worker.py`` process."""


def pinned_peers(hidden: tuple[int, ...], batch: int, args) -> dict:
    """Updates/s of every contestant in its own process pinned to core ``args.core``, one block each in
    turn (the order rotating every round), so that all of them see the same minute of the machine;
    idle workers wait on their stdin and take no CPU."""
    worker = str(Path(__file__).with_name("update_worker.py"))
    one_thread = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                  "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
                  "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}
    procs = {}
    for kind in PEERS:
        python = sys.executable if kind.startswith("ours") else args.peers
        cmd = ["taskset", "-c", str(args.core), python, worker, kind, "--hidden", ",".join(map(str, hidden)),
               "--batch", str(batch), "--block", str(args.updates)]
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                env={**os.environ, **one_thread})
        if proc.stdout.readline().strip() != "ready":
            raise SystemExit(f"the {kind} worker did not start: {' '.join(cmd)}")
        procs[kind] = proc
    times: dict[str, list[float]] = {k: [] for k in PEERS}
    for r in range(args.repeats):
        for kind in PEERS[r % len(PEERS):] + PEERS[:r % len(PEERS)]:
            procs[kind].stdin.write(f"{args.updates}\n")
            procs[kind].stdin.flush()
            times[kind].append(float(procs[kind].stdout.readline()))
    for proc in procs.values():
        proc.stdin.write("quit\n")
        proc.stdin.flush()
        proc.wait()
    rates = {k: args.updates / statistics.median(v) for k, v in times.items()}
    return {"hidden": list(hidden), "batch": batch, "core": args.core, "updates_per_s": rates,
            "ours_over_sbx": rates["ours"] / rates["sbx"], "ours_over_sbx_fused": rates["ours"] / rates["sbx-fused"],
            "ours_over_sb3": rates["ours"] / rates["sb3"], "iql_over_ours": rates["ours-iql"] / rates["ours"],
            "compiled_over_sbx": rates["ours-compiled"] / rates["sbx"],
            "compiled_over_sbx_fused": rates["ours-compiled"] / rates["sbx-fused"],
            "compiled_over_ours": rates["ours-compiled"] / rates["ours"],
            "iql_compiled_over_sac_compiled": rates["ours-iql-compiled"] / rates["ours-compiled"]}


def print_peers(r: dict) -> None:
    rates = r["updates_per_s"]
    print(f"\npinned to core {r['core']}, {'x'.join(map(str, r['hidden']))} / batch {r['batch']}, updates/s: "
          + ", ".join(f"{k} {v:.1f}" for k, v in rates.items()))
    print(f"  ours / sbx {r['ours_over_sbx']:.2f}, ours / sbx (all updates in one jitted call) "
          f"{r['ours_over_sbx_fused']:.2f}, ours / SB3 {r['ours_over_sb3']:.2f}; IQL / our SAC {r['iql_over_ours']:.2f}")
    print(f"  compiled (compile=True) / sbx {r['compiled_over_sbx']:.2f}, / sbx in one jitted call "
          f"{r['compiled_over_sbx_fused']:.2f}, / ours eager {r['compiled_over_ours']:.2f}; compiled IQL / compiled SAC "
          f"{r['iql_compiled_over_sac_compiled']:.2f}")


def train_policy_rate(rev: str, steps: int, repeats: int) -> dict:
    """End-to-end steps/s of ``prefdata train-policy --env walker --sac small`` at ``rev`` and here."""
    tmp = Path(tempfile.mkdtemp())
    old = tmp / "baseline"
    old.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
    times: dict[str, list[float]] = {"baseline": [], "ours": []}
    for r in range(repeats):
        for name, tree in (("baseline", old), ("ours", ROOT)):
            out = tmp / f"{name}-{r}"
            cmd = [sys.executable, "-m", "prefdata.cli", "train-policy", "--env", "walker", "--sac", "small",
                   "--steps", str(steps), "--random-steps", "1000", "--snapshots", "2", "--eval-episodes", "1",
                   "--out", str(out), "--json"]
            env = {**os.environ, "PYTHONPATH": str(tree)}
            start = time.perf_counter()
            subprocess.run(cmd, cwd=tree, env=env, check=True, capture_output=True)
            times[name].append(time.perf_counter() - start)
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"steps": steps, "baseline_s": med["baseline"], "ours_s": med["ours"],
            "baseline_steps_per_s": steps / med["baseline"], "ours_steps_per_s": steps / med["ours"],
            "ratio": med["baseline"] / med["ours"]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", default=BASELINE_REV, help="git revision whose prefdata/sac.py is the baseline")
    p.add_argument("--shapes", default="128x128,256x256", help="hidden widths per shape, comma-separated")
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--updates", type=int, default=300, help="updates per timed block")
    p.add_argument("--repeats", type=int, default=5, help="interleaved blocks per contestant (median)")
    p.add_argument("--no-sb3", action="store_true")
    p.add_argument("--train-policy", type=int, default=0, metavar="STEPS",
                   help="also time train-policy end to end for STEPS env steps (both commits; 0: skip)")
    p.add_argument("--peers", metavar="PYTHON", default=None,
                   help="the python of a side environment with sbx and SB3: also time every contestant pinned to one "
                        "core in its own process (sbx, SB3, ours, our IQL), blocks interleaved")
    p.add_argument("--core", type=int, default=0, help="the core the pinned contestants share")
    p.add_argument("--pinned-only", action="store_true", help="skip the in-process table (baseline commit, one thread)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    torch.set_num_threads(1)
    report = {"cpu": cpu_name(), "torch": torch.__version__, "threads": 1, "shapes": [], "pinned": []}
    print(f"CPU: {report['cpu']}; torch {torch.__version__}, 1 thread; baseline {args.baseline}")
    if args.peers:
        for shape in args.shapes.split(","):
            report["pinned"].append(pinned_peers(tuple(int(w) for w in shape.split("x")), args.batch, args))
            print_peers(report["pinned"][-1])
    if args.pinned_only:
        if args.json:
            print(json.dumps(report, indent=1))
        return
    baseline = load_baseline(args.baseline)
    for shape in args.shapes.split(","):
        hidden = tuple(int(w) for w in shape.split("x"))
        r = bench_shape(hidden, args.batch, args, baseline)
        report["shapes"].append(r)
        base_rate = r["rows"][f"baseline {args.baseline}"]["updates_per_s"]
        sb3 = r["rows"].get("stable-baselines3 SAC", {}).get("updates_per_s")
        print(f"\n{shape} / batch {args.batch}: sgemm {r['sgemm_gflops']:.1f} GFLOP/s")
        print(f"  {'agent':<28}{'updates/s':>10}{'GFLOP/upd':>11}{'% sgemm':>9}{'x base':>8}{'x SB3':>7}")
        for name, row in r["rows"].items():
            share = "" if row["share_of_sgemm"] is None else f"{100 * row['share_of_sgemm']:.0f}%"
            gf = "" if row["gflop_per_update"] != row["gflop_per_update"] else f"{row['gflop_per_update']:.3f}"
            vs_sb3 = f"{row['updates_per_s'] / sb3:.2f}" if sb3 else ""
            print(f"  {name:<28}{row['updates_per_s']:>10.1f}{gf:>11}{share:>9}{row['updates_per_s'] / base_rate:>8.2f}"
                  f"{vs_sb3:>7}")
    for r in report["shapes"]:
        rows = r["rows"]
        ratio = rows["ours (prefdata.rl)"]["updates_per_s"] / rows["IQL (prefdata.rl.iql)"]["updates_per_s"]
        print(f"IQL at {'x'.join(map(str, r['hidden']))}: the SAC update's rate is {ratio:.2f}x IQL's (target: <= 1.2)")
    if args.train_policy:
        tp = train_policy_rate(args.baseline, args.train_policy, max(1, args.repeats // 2))
        report["train_policy"] = tp
        print(f"\ntrain-policy walker --sac small, {tp['steps']} steps: baseline {tp['baseline_steps_per_s']:.1f} steps/s, "
              f"ours {tp['ours_steps_per_s']:.1f} steps/s, ratio {tp['ratio']:.2f}")
    if args.json:
        print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
