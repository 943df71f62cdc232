"""The package as a user outside the repository gets it: a wheel built from the working tree,
installed into a fresh virtual environment in a temporary folder, its console scripts run from
there. The fresh environment borrows the test environment's installed dependencies (a ``.pth``
line), not its editable install of this checkout, so the code that runs is the wheel's."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SKIP = shutil.ignore_patterns(".git", ".venv", ".peers", "runs", "build", "dist", "*.egg-info", "__pycache__", "*.h5",
                              "logs", "docs", "tests", "benchmarks")


def _run(cmd: list[str], cwd: Path, env: dict) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))}:\n{proc.stderr[-3000:]}"
    return proc


@pytest.mark.slow
def test_the_wheel_installs_and_runs_outside_the_checkout(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MUJOCO_GL"] = env.get("MUJOCO_GL", "osmesa")
    source = tmp_path / "source"
    shutil.copytree(ROOT, source, ignore=SKIP)
    _run([sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(tmp_path / "dist"), str(source)],
         tmp_path, env)
    wheel = next((tmp_path / "dist").glob("prefdata-*.whl"))
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path, env)
    python = venv / "bin" / "python"
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path,
                     env).stdout.strip())
    (site / "borrowed-dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--quiet", str(wheel)],
         tmp_path, env)
    work = tmp_path / "work"
    work.mkdir()
    where = _run([str(python), "-c", "import prefdata, bench, eval, reward_learning; print(prefdata.__file__)"], work, env)
    assert Path(where.stdout.strip()).is_relative_to(venv), "the checkout's code ran, not the wheel's"
    bin_ = venv / "bin"
    _run([str(bin_ / "prefdata"), "generate", "--env", "walker", "--n", "50", "--episodes", "4", "--heldout", "4",
          "--teacher", "mistake", "--out", "d.h5"], work, env)
    _run([str(bin_ / "reward-train"), "d.h5", "--out", "runs/r", "--hidden", "32", "--epochs", "3"], work, env)
    result = json.loads(_run([str(bin_ / "reward-eval"), "runs/r", "--dataset", "d.h5", "--json"], work, env).stdout)
    assert -1 <= result["spearman_episode"] <= 1 and result["n_episodes"] == 4
