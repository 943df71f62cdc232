"""Offscreen MuJoCo rendering of stored physics states: one frame per step of a segment.

The pool stores per step ``physics`` (S, P) float64 = concat(qpos, qvel[, mocap_pos, mocap_quat]) and
a ``physics_layout`` dict naming the domain (``dmc`` or ``metaworld``), the env and nq, nv (and
nmocap where mocap columns follow). A frame is: set qpos/qvel, ``mj_forward``, render from the env's
camera. DMControl models come from ``dm_control.suite``, Meta-world models from its gymnasium env.

OpenGL: MUJOCO_GL defaults to ``osmesa`` here (software, works on any CPU machine with Debian's
libosmesa6); set MUJOCO_GL=egl on a GPU machine. The GL context belongs to the thread that made the
renderer, so a ``FrameRenderer`` is made and used in one thread only, and OSMesa draws garbage
when two are open at once in one thread: close one before making the next.
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from prefdata.common.errors import PrefDataError

os.environ.setdefault("MUJOCO_GL", "osmesa")

DMC_CAMERAS = {"walker": "side", "cheetah": "side", "hopper": "side", "quadruped": "y", "humanoid": "side"}
"""The camera each DMControl domain is filmed from; other domains use their first camera."""
METAWORLD_CAMERA = "corner2"
METAWORLD_VERSION = "v3"


@dataclass
class Scene:
    """The model a dataset's physics state belongs to. ``model`` is a ``mujoco.MjModel``; nq, nv,
    nmocap give the column layout of a physics row."""

    model: object
    camera: str
    env: str
    domain: str
    nq: int
    nv: int
    nmocap: int = 0
    upside_down: bool = False
    """Meta-world's corner cameras film upside down; frames are turned by 180 degrees."""
    setup: Callable[[int], None] | None = None
    """Called with an episode's seed before its steps are shown (Meta-world places objects then)."""

    @property
    def width(self) -> int:
        """Columns a physics row needs."""
        return self.nq + self.nv + 7 * self.nmocap


def scene_for(layout: dict, physics_width: int | None = None) -> Scene:
    """Load the model named by a ``physics_layout`` and check that the stored state fits it."""
    if not layout:
        raise PrefDataError("the pool's physics state has no layout (physics_layout attribute); cannot render it")
    domain = layout.get("domain")
    env = str(layout.get("env", ""))
    setup = None
    if domain == "dmc":
        model, camera = _dmc_model(env, str(layout.get("env_id", "")))
    elif domain == "metaworld":
        model, camera, setup = _metaworld_model(env)
    else:
        raise PrefDataError(f"the renderer supports DMControl ('dmc') and Meta-world ('metaworld') physics, "
                            f"not domain {domain!r} (env {env!r})")
    scene = Scene(model=model, camera=camera, env=env, domain=str(domain), nq=int(layout.get("nq", -1)),
                  nv=int(layout.get("nv", -1)), nmocap=int(layout.get("nmocap", 0)),
                  upside_down=domain == "metaworld", setup=setup)
    if (scene.nq, scene.nv) != (model.nq, model.nv):
        raise PrefDataError(f"the physics layout says nq={scene.nq}, nv={scene.nv}, but the {env} model has "
                            f"nq={model.nq}, nv={model.nv}: the state belongs to another model")
    if scene.nmocap and scene.nmocap != model.nmocap:
        raise PrefDataError(f"the physics layout has {scene.nmocap} mocap bodies, the {env} model {model.nmocap}")
    if physics_width is not None and physics_width < scene.width:
        raise PrefDataError(f"physics rows have {physics_width} columns, the layout needs {scene.width}")
    return scene


def _dmc_model(env: str, env_id: str):
    from dm_control import suite

    candidates = [env] + [env_id.replace(sep, " ").split()[0] for sep in ("-", "_", "/", ":") if env_id]
    domain = next((c for c in candidates if c in suite.TASKS_BY_DOMAIN), None)
    if domain is None:
        raise PrefDataError(f"{env!r} is not a DMControl domain the renderer knows "
                            f"({', '.join(sorted(suite.TASKS_BY_DOMAIN))})")
    task = suite.TASKS_BY_DOMAIN[domain][0]
    physics = suite.load(domain, task).physics
    model = physics.model.ptr
    names = [model.camera(i).name for i in range(model.ncam)]
    camera = DMC_CAMERAS.get(domain, names[0] if names else "")
    return model, camera


def _metaworld_model(env: str):
    """The task's model, and the reset that places its objects for an episode seed.

    Meta-world moves the task's objects (window, door, goal) by editing the model at reset, and
    the stored state does not hold them. As the simulator rollouts do (prefdata.envs, which
    records this in the layout's ``setup``), the episode seed picks the task variant
    ``tasks[seed % len(tasks)]`` of an MT1 env made with seed 0 and seeds the reset."""
    import warnings

    import gymnasium as gym

    name = env if env.endswith(f"-{METAWORLD_VERSION}") else f"{env}-{METAWORLD_VERSION}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import metaworld  # noqa: F401  (registers the Meta-World/ gymnasium ids)

        try:
            made = gym.make("Meta-World/MT1", env_name=name, seed=0, disable_env_checker=True)
        except (ValueError, KeyError, gym.error.Error) as e:
            raise PrefDataError(f"{env!r} is not a Meta-world task the renderer can load ({e})") from None
    # Meta-world's env, below gymnasium's wrappers, has attributes the Env type does not declare.
    wrapper: Any = made
    while not hasattr(wrapper, "tasks"):
        wrapper = wrapper.env
    tasks = list(wrapper.tasks)
    task_env: Any = made.unwrapped

    def setup(seed: int) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            task_env.set_task(tasks[seed % len(tasks)])
            task_env.reset(seed=seed % 2**32)

    return task_env.model, METAWORLD_CAMERA, setup


class FrameRenderer:
    """Renders physics rows of one scene to RGB frames. Use from one thread only (GL context)."""

    def __init__(self, scene: Scene, width: int = 160, height: int = 120):
        import mujoco

        self._mujoco = mujoco
        self.scene = scene
        self.data = mujoco.MjData(scene.model)
        try:
            self.renderer = mujoco.Renderer(scene.model, height=height, width=width)
        except Exception as e:  # MuJoCo raises plain exceptions for a missing GL library
            raise PrefDataError(f"cannot open an offscreen OpenGL context (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): "
                                f"{e}; on a CPU machine install libosmesa6 and set MUJOCO_GL=osmesa") from None

    def frames(self, physics: np.ndarray, episode_seed: int | None = None) -> np.ndarray:
        """physics: (T, P) float64 rows of one episode, whose seed is ``episode_seed`` ->
        (T, height, width, 3) uint8 frames."""
        s = self.scene
        if s.setup is not None:
            if episode_seed is None:
                raise PrefDataError(f"rendering {s.env} needs the episode's seed (its objects are placed at reset)")
            s.setup(int(episode_seed))
        out = []
        for row in np.asarray(physics, dtype=np.float64):
            self.data.qpos[:] = row[: s.nq]
            self.data.qvel[:] = row[s.nq: s.nq + s.nv]
            if s.nmocap:
                k = s.nq + s.nv
                self.data.mocap_pos[:] = row[k: k + 3 * s.nmocap].reshape(-1, 3)
                self.data.mocap_quat[:] = row[k + 3 * s.nmocap: k + 7 * s.nmocap].reshape(-1, 4)
            self._mujoco.mj_forward(s.model, self.data)
            self.renderer.update_scene(self.data, camera=s.camera)
            frame = self.renderer.render()
            out.append(frame[::-1, ::-1].copy() if s.upside_down else frame.copy())
        return np.stack(out)

    def close(self) -> None:
        self.renderer.close()


def frame_strip(frames: np.ndarray, quality: int = 88) -> bytes:
    """(T, h, w, 3) uint8 frames -> one JPEG of the frames side by side, (h, T * w): the page plays
    it by moving the visible window, so one request carries a whole clip."""
    from PIL import Image

    T, h, w, _ = frames.shape
    strip = np.ascontiguousarray(frames.transpose(1, 0, 2, 3).reshape(h, T * w, 3))
    buf = io.BytesIO()
    Image.fromarray(strip).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()
