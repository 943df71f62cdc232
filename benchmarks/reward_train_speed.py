"""Reward-training speed and memory: the official-style per-member loop beside reward_learning.

    python benchmarks/reward_train_speed.py speed      # step time and % of sgemm, 1 and 2 threads, +-mixup
    python benchmarks/reward_train_speed.py speed --dataset datasets/walker-mistake-n1000-seed0.h5 \
        --schedule mcp --steps 25 --threads 1 [--metrics-every 100]   # the quick-start file
    python benchmarks/reward_train_speed.py memory     # peak RSS training on a 1M-pair dataset
    python benchmarks/reward_train_speed.py parallel   # two 1-thread processes vs one 2-thread process
    python benchmarks/reward_train_speed.py speed --device cuda --threads 1 --steps 50   # on a GPU machine

The reference loop is written here from the description of the PEBBLE / MCP code (not copied): the
labelled pairs' segments live in RAM as (N, H, D) arrays; every step, for each member, numpy fancy
indexing picks its batch, each segment batch is copied into a new tensor, the two segments run as
two forward passes, the loss is added up, ``.item()`` reads loss and accuracy per member, and one
backward and Adam step follow. MCP's variant mixes the gathered numpy batch with one lambda and one
shuffle and runs the original and mixed pairs together.

Both sides train the same model on the same pairs for the same number of gradient steps, in this
process, interleaved (medians of repeats), since the machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
# cuBLAS reads this when its first handle is made; reward_learning trains with deterministic
# algorithms, and the sgemm measurement may touch the GPU first
os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")

import reward_learning as rl  # noqa: E402
from prefdata.format import load as load_dataset  # noqa: E402
from prefdata.generate import GenerateConfig, generate  # noqa: E402
from prefdata.synthetic import SyntheticSource  # noqa: E402
from prefdata.teachers import Annotator, parse_teacher  # noqa: E402
from reward_learning.batches import read_pairs  # noqa: E402

OBS, ACT, H = 24, 6, 50  # a walker-sized problem: D = 30, DMControl segments of 50 steps


def make_data(path: Path, n_pairs: int, episodes: int = 20, episode_length: int = 1000) -> Path:
    if path.exists():
        return path
    source = SyntheticSource(obs_dim=OBS, act_dim=ACT, episode_length=episode_length)
    config = GenerateConfig(n_pairs=n_pairs, annotators=[Annotator("mistake", parse_teacher("mistake"))],
                            segment_length=H, n_pool_episodes=episodes, n_heldout=0, seed=0)
    return generate(source, config, path)


# ------------------------------------------------------------------------------ the reference loop

class ReferenceTrainer:
    """The official-style loop: separate member MLPs, pairs materialised in RAM."""

    def __init__(self, seg0: np.ndarray, seg1: np.ndarray, label: np.ndarray, hidden: int, layers: int,
                 members: int, lr: float, batch: int, beta: float | None, seed: int, device: str = "cpu"):
        self.seg0, self.seg1, self.label = seg0, seg1, label  # (N, H, D), (N, H, D), (N, 2)
        self.device = torch.device(device)
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self.members, self.batch, self.beta = members, batch, beta
        self.nets = []
        for _ in range(members):
            mods, d = [], seg0.shape[-1]
            for _ in range(layers):
                mods += [nn.Linear(d, hidden), nn.LeakyReLU()]
                d = hidden
            mods += [nn.Linear(d, 1), nn.Tanh()]
            self.nets.append(nn.Sequential(*mods).to(self.device))
        params = [p for net in self.nets for p in net.parameters()]
        self.optimizer = torch.optim.Adam(params, lr=lr)

    def r_hat_member(self, x: np.ndarray, member: int) -> torch.Tensor:
        return self.nets[member](torch.from_numpy(x).float().to(self.device))

    def train(self, steps: int) -> None:
        n = len(self.label)
        spe = math.ceil(n / self.batch)
        done = 0
        while done < steps:
            perms = [self.rng.permutation(n) for _ in range(self.members)]
            for epoch in range(spe):
                if done == steps:
                    return
                self.optimizer.zero_grad()
                loss = 0.0
                for m in range(self.members):
                    idxs = perms[m][epoch * self.batch:min((epoch + 1) * self.batch, n)]
                    s0, s1, y = self.seg0[idxs], self.seg1[idxs], self.label[idxs]
                    if self.beta is not None:
                        lam = self.rng.beta(self.beta, self.beta)
                        shuffle = self.rng.permutation(len(idxs))
                        s0 = np.concatenate([s0, lam * s0 + (1 - lam) * s0[shuffle]])
                        s1 = np.concatenate([s1, lam * s1 + (1 - lam) * s1[shuffle]])
                        y = np.concatenate([y, lam * y + (1 - lam) * y[shuffle]])
                    target = torch.from_numpy(y).float().to(self.device)
                    r1 = self.r_hat_member(s0, m).sum(axis=1)
                    r2 = self.r_hat_member(s1, m).sum(axis=1)
                    r_hat = torch.cat([r1, r2], axis=-1)
                    curr = -(target * torch.log_softmax(r_hat, dim=-1)).sum(-1).mean()
                    loss = loss + curr
                    _ = curr.item()
                    _, predicted = torch.max(r_hat.data, 1)
                    _ = (predicted == target.argmax(-1)).sum().item()
                loss.backward()
                self.optimizer.step()
                done += 1


def reference_arrays(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs of a dataset materialised as the reference keeps them: seg0, seg1 (N, H, D), label (N, 2)."""
    with load_dataset(path) as ds:
        pairs = read_pairs(ds)
        feats = np.concatenate([ds.pool.obs, ds.pool.act], axis=1)
    steps = pairs.start[..., None] + np.arange(H)
    return feats[steps[:, 0]], feats[steps[:, 1]], pairs.label


# ------------------------------------------------------------------------------ measurements

def device_name(device: str) -> str:
    """The card (CUDA) or the CPU model (/proc/cpuinfo) that ran the measurement."""
    if device.startswith("cuda"):
        return torch.cuda.get_device_name(torch.device(device))
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown CPU"


def sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def sgemm_rate(threads: int, device: str = "cpu", reps: int = 20) -> tuple[float, float]:
    """GFLOP/s of the (12800 x 256) @ (256 x 256) float32 matmul that dominates a step, by wall clock
    and by CPU time (process_time: what the cores did while this process ran, which a shared
    machine's other load disturbs much less). Medians over ``reps``."""
    torch.set_num_threads(threads)
    a, b = torch.randn(12800, 256, device=device), torch.randn(256, 256, device=device)
    for _ in range(3):
        a @ b
    wall, cpu = [], []
    for _ in range(reps):
        sync(device)
        t, c = time.perf_counter(), time.process_time()
        for _ in range(5):
            a @ b
        sync(device)
        wall.append((time.perf_counter() - t) / 5)
        cpu.append((time.process_time() - c) / 5)
    flops = 2 * 12800 * 256 * 256
    return flops / statistics.median(wall) / 1e9, flops / statistics.median(cpu) / 1e9


def step_flops(rows: int, d: int, hidden: int, layers: int, members: int) -> float:
    """Model FLOPs of one step: 3x the forward matmuls (forward, input and weight gradients)."""
    per_row = 2 * (d * hidden + (layers - 1) * hidden * hidden + hidden)
    return 3 * per_row * rows * members


def cmd_speed(args) -> None:
    tmp = Path(args.workdir)
    data = Path(args.dataset) if args.dataset else make_data(tmp / f"speed-{args.pairs}.h5", args.pairs)
    seg0, seg1, label = reference_arrays(data)
    results = []
    for threads in args.threads:
        rate, cpu_rate = sgemm_rate(threads, args.device)
        for mixup in ("none", f"beta={args.beta}"):
            beta = None if mixup == "none" else args.beta
            config = rl.TrainConfig(hidden=args.hidden, layers=args.layers, batch=args.batch, mixup=mixup,
                                    threads=threads, val_fraction=0.1 if args.dataset else 0.0, epochs=10**6,
                                    max_steps=args.steps, device=args.device, schedule=args.schedule,
                                    metrics_every=args.metrics_every)
            ref_t, our_t, ref_cpu, our_cpu, one_t = [], [], [], [], []
            for rep in range(args.repeats):
                torch.set_num_threads(threads)
                ref = ReferenceTrainer(seg0, seg1, label, args.hidden, args.layers, 3, 3e-4, args.batch, beta, rep,
                                       args.device)
                sync(args.device)
                t, c = time.perf_counter(), time.process_time()
                ref.train(args.steps)
                sync(args.device)
                ref_t.append((time.perf_counter() - t) / args.steps)
                ref_cpu.append((time.process_time() - c) / args.steps)
                with tempfile.TemporaryDirectory(dir=tmp) as d:
                    t, c = time.perf_counter(), time.process_time()
                    rl.train(data, config, Path(d) / "run")
                    our_t.append((time.perf_counter() - t) / args.steps)
                    our_cpu.append((time.process_time() - c) / args.steps)
                with tempfile.TemporaryDirectory(dir=tmp) as d:  # the run's fixed cost: the same run, one step
                    t = time.perf_counter()
                    rl.train(data, dataclasses.replace(config, max_steps=1), Path(d) / "run")
                    one_t.append(time.perf_counter() - t)
            rows = 2 * args.batch * H * (2 if beta else 1)
            flops = step_flops(rows, OBS + ACT, args.hidden, args.layers, 3)
            r, o = statistics.median(ref_t), statistics.median(our_t)
            rc, oc = statistics.median(ref_cpu), statistics.median(our_cpu)
            # The step alone: a whole run's time less the same run stopped after one step, per further step
            # (the run's fixed cost, opening the file, hashing it, writing weights and metrics, is paid once).
            step = (args.steps * o - statistics.median(one_t)) / (args.steps - 1) if args.steps > 1 else o
            results.append({"device": args.device, "metrics_every": args.metrics_every, "threads": threads, "mixup": mixup,
                            "step_gflop": round(flops / 1e9, 1),
                            "sgemm_gflops_wall": round(rate, 1), "sgemm_gflops_cpu": round(cpu_rate, 1),
                            "ref_ms_per_step": round(1e3 * r, 1), "ours_ms_per_step": round(1e3 * o, 1),
                            "speedup_wall": round(r / o, 3), "ours_step_ms": round(1e3 * step, 1),
                            "speedup_step": round(r / step, 3),
                            "ours_step_pct_sgemm_wall": round(100 * flops / step / 1e9 / rate, 1),
                            "ref_pct_sgemm_wall": round(100 * flops / r / 1e9 / rate, 1),
                            "ours_pct_sgemm_wall": round(100 * flops / o / 1e9 / rate, 1),
                            "ref_cpu_ms": round(1e3 * rc, 1), "ours_cpu_ms": round(1e3 * oc, 1),
                            "speedup_cpu": round(rc / oc, 3),
                            "ref_pct_sgemm_cpu": round(100 * flops / rc / 1e9 / cpu_rate, 1),
                            "ours_pct_sgemm_cpu": round(100 * flops / oc / 1e9 / cpu_rate, 1)})
            print(json.dumps(results[-1]), flush=True)
            print(f"{device_name(args.device)}, metrics every {args.metrics_every} epoch(s), {threads} thread(s), "
                  f"mixup {mixup}: member loop "
                  f"{1e3 * r:.1f} ms, ours {1e3 * o:.1f} ms a step: ratio {r / o:.2f}x; ours at "
                  f"{results[-1]['ours_pct_sgemm_wall']}% of sgemm ({rate:.0f} GFLOP/s); the step alone (run less its "
                  f"fixed cost) {1e3 * step:.1f} ms: ratio {r / step:.2f}x, {results[-1]['ours_step_pct_sgemm_wall']}% "
                  f"of sgemm", flush=True)
    print(f"load average at the end: {os.getloadavg()}")
    print("ours = whole reward_learning.train() calls (dataset open, hashing, checkpoints, weights)")


def peak_rss_mb() -> float:
    """This process's peak resident set (VmHWM). Not ru_maxrss: Linux carries that across exec from
    the forked parent, which here has just built the big dataset."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


def cmd_memory(args) -> None:
    tmp = Path(args.workdir)
    t = time.perf_counter()
    data = make_data(tmp / "million.h5", 1_000_000, episodes=100)
    print(f"dataset {data}: {data.stat().st_size / 1e6:.0f} MB on disk ({time.perf_counter() - t:.0f} s to make)")
    code = (f"import sys, time; sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})\n"
            "from reward_train_speed import peak_rss_mb\n"
            "import torch\n"
            "print('rss_after_import_torch_mb', peak_rss_mb())\n"
            "import reward_learning as rl\n"
            f"c = rl.TrainConfig(max_steps={args.steps}, mixup={args.mixup!r}, threads=1)\n"
            "t = time.perf_counter()\n"
            f"rl.train({str(data)!r}, c, {str(tmp / 'million-run')!r}, force=True)\n"
            "print('train_seconds', round(time.perf_counter() - t, 1))\n"
            "print('peak_rss_mb', peak_rss_mb())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    print(out.strip())
    n, d = 1_000_000, OBS + ACT
    print(f"reference in RAM: 2 segments x {H} steps x {d} floats x 4 B x {n} pairs = "
          f"{2 * H * d * 4 * n / 1e9:.1f} GB (computed, not run: it would need that much RAM)")


def cmd_parallel(args) -> None:
    tmp = Path(args.workdir)
    data = make_data(tmp / f"speed-{args.pairs}.h5", args.pairs)
    code = (f"import sys; sys.path.insert(0, {str(Path(__file__).resolve().parents[1])!r})\n"
            "import reward_learning as rl, tempfile, pathlib\n"
            "threads, steps = int(sys.argv[1]), int(sys.argv[2])\n"
            "c = rl.TrainConfig(max_steps=steps, threads=threads, val_fraction=0.0, epochs=10**6)\n"
            f"d = tempfile.mkdtemp(dir={str(tmp)!r})\n"
            f"rl.train({str(data)!r}, c, pathlib.Path(d) / 'run')\n")
    pairs = args.steps * 3 * args.batch  # pairs seen per process: steps x members x batch

    def launch(threads: int, copies: int) -> float:
        t = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", code, str(threads), str(args.steps)]) for _ in range(copies)]
        for p in procs:
            if p.wait() != 0:
                raise SystemExit("a training process failed")
        return time.perf_counter() - t

    one_two_thread = launch(2, 1)
    two_one_thread = launch(1, 2)
    print(json.dumps({"one process x 2 threads": {"seconds": round(one_two_thread, 1),
                                                   "pairs_per_s": round(pairs / one_two_thread)},
                      "two processes x 1 thread": {"seconds": round(two_one_thread, 1),
                                                   "pairs_per_s": round(2 * pairs / two_one_thread)}}))
    print(f"load average at the end: {os.getloadavg()}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("speed", "memory", "parallel"))
    p.add_argument("--workdir", default=tempfile.gettempdir() + "/reward_bench")
    p.add_argument("--pairs", type=int, default=1280, help="labelled pairs for speed/parallel")
    p.add_argument("--dataset", default=None, help="speed: train on this dataset (e.g. the quick-start file, walker "
                                                   "obs 24 + act 6) instead of a synthetic one")
    p.add_argument("--metrics-every", type=int, default=1, help="speed: ours' train.metrics_every (1: validation and "
                                                                "memorisation every epoch, as reward-train's default)")
    p.add_argument("--schedule", default="pebble", choices=("pebble", "mcp"), help="speed: ours' schedule")
    p.add_argument("--steps", type=int, default=8, help="gradient steps per measurement")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--hidden", type=int, default=256)
    p.add_argument("--layers", type=int, default=3)
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--beta", type=float, default=8.0)
    p.add_argument("--mixup", default="none", help="mixup of the memory run")
    p.add_argument("--device", default="cpu", help="speed: cpu or cuda (on a GPU: add --threads 1; "
                                                   "CPU-time columns are then meaningless)")
    args = p.parse_args()
    Path(args.workdir).mkdir(parents=True, exist_ok=True)
    {"speed": cmd_speed, "memory": cmd_memory, "parallel": cmd_parallel}[args.what](args)


if __name__ == "__main__":
    main()
