"""k-NN state entropy: the chunked top-k of reward_learning.online.entropy against the reference approach
(all distances of the batch to the buffer concatenated, then kthvalue, as PEBBLE's
``compute_state_entropy``), side by side in one process on one thread.

    PYTHONPATH=. python benchmarks/pebble_knn.py [--buffer 100000] [--batch 1024] [--dim 24]

Prints median seconds per call, the ratio, the largest temporary (bytes) each approach holds, and
checks that both give the same distances.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from reward_learning.online.entropy import knn_distance


def reference(x: torch.Tensor, ref: torch.Tensor, k: int, chunk: int = 10000) -> torch.Tensor:
    dists = torch.cat([torch.cdist(x, ref[a:a + chunk]) for a in range(0, len(ref), chunk)], dim=1)
    return dists.kthvalue(k, dim=1).values


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--buffer", type=int, default=100000)
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--dim", type=int, default=24)
    p.add_argument("--k", type=int, default=6, help="k + 1 = 6: PEBBLE's k = 5 plus the point itself")
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args()
    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    ref = torch.randn(args.buffer, args.dim, generator=g)
    x = ref[torch.randint(0, args.buffer, (args.batch,), generator=g)]
    methods = {"reference": reference, "chunked top-k": knn_distance}
    times: dict[str, list[float]] = {n: [] for n in methods}
    results: dict[str, torch.Tensor] = {}
    for _ in range(args.repeats):  # interleaved, so load changes hit both alike
        for name, fn in methods.items():
            t = time.perf_counter()
            results[name] = fn(x, ref, args.k)
            times[name].append(time.perf_counter() - t)
    same = torch.allclose(results["reference"], results["chunked top-k"])
    med = {n: statistics.median(t) for n, t in times.items()}
    print(f"buffer {args.buffer} x {args.dim}, batch {args.batch}, k {args.k}, 1 thread")
    for n, s in med.items():
        mem = args.batch * (args.buffer if n == "reference" else 10000 + args.k) * 4
        print(f"  {n:14s} {s * 1000:8.1f} ms/call  largest temporary {mem / 2**20:8.1f} MiB")
    print(f"  ratio reference / chunked: {med['reference'] / med['chunked top-k']:.2f}; same distances: {same}")


if __name__ == "__main__":
    main()
