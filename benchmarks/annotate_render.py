"""How long a person would wait for a clip: rendered on request (baseline) vs served from the cache
that the background worker fills ahead. Walker, random actions, 50-step segments, one process.

    MUJOCO_GL=osmesa python benchmarks/annotate_render.py [--frames 50] [--width 160 --height 120]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "osmesa")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from prefdata.annotate.clips import ClipWorker  # noqa: E402
from prefdata.annotate.render import FrameRenderer, frame_strip, scene_for  # noqa: E402


def walker_physics(steps: int, seed: int = 0) -> np.ndarray:
    from dm_control import suite

    env = suite.load("walker", "walk", task_kwargs={"random": seed})
    env.reset()
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(steps):
        env.step(rng.uniform(-1, 1, env.action_spec().shape))
        rows.append(np.concatenate([env.physics.data.qpos, env.physics.data.qvel]))
    return np.array(rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=50)
    p.add_argument("--clips", type=int, default=6)
    p.add_argument("--width", type=int, default=160)
    p.add_argument("--height", type=int, default=120)
    args = p.parse_args()
    H = args.frames
    physics = walker_physics(H * args.clips)
    steps = np.arange(H * args.clips).reshape(args.clips, H)
    scene = scene_for({"domain": "dmc", "env": "walker", "nq": 9, "nv": 9})

    renderer = FrameRenderer(scene, args.width, args.height)
    t = time.perf_counter()
    for seg in range(args.clips):
        frame_strip(renderer.frames(physics[steps[seg]]))
    on_request = (time.perf_counter() - t) / args.clips
    renderer.close()

    with tempfile.TemporaryDirectory() as cache:
        worker = ClipWorker(scene, physics, steps, np.zeros(args.clips, np.int64), cache, args.width, args.height).start()
        worker.plan(range(args.clips))
        for seg in range(args.clips):
            worker.clip(seg)
        t = time.perf_counter()
        for seg in range(args.clips):
            worker.clip(seg).read_bytes()
        cached = (time.perf_counter() - t) / args.clips
        worker.stop()

    print(f"walker, {H} frames of {args.width}x{args.height}, MUJOCO_GL={os.environ['MUJOCO_GL']}")
    print(f"rendered on request (baseline): {on_request * 1000:8.1f} ms per clip ({on_request / H * 1000:.1f} ms per frame)")
    print(f"from the cache filled ahead:    {cached * 1000:8.3f} ms per clip")
    print(f"ratio: {on_request / cached:.0f}x less waiting")


if __name__ == "__main__":
    main()
