"""The nine tasks: names, dims, key order, seeding, and physics states that reproduce observations."""

import mujoco
import numpy as np
import pytest

from prefdata.common.errors import PrefDataError
from prefdata.envs import ENVS, env_names, env_spec, make_env

DIMS = {"walker": (24, 6), "cheetah": (17, 6), "quadruped": (78, 12)}


def test_names_and_full_ids_resolve_to_the_same_spec():
    for spec in ENVS.values():
        assert env_spec(spec.name) is env_spec(spec.env_id)
    assert len(env_names()) == 9
    assert env_spec("walker").default_segment_length == 50
    assert env_spec("door-open").default_segment_length == 25


def test_unknown_env_names_the_known_ones():
    with pytest.raises(PrefDataError, match="unknown env 'walker-run'.*walker-walk"):
        env_spec("walker-run")


@pytest.mark.slow
@pytest.mark.parametrize("name", list(ENVS))
def test_every_env_is_seeded_and_reports_physics(name):
    env = make_env(name)
    spec = env.spec
    if name in DIMS:
        assert (env.obs_dim, env.act_dim) == DIMS[name]
    else:
        assert (env.obs_dim, env.act_dim) == (39, 4)
    layout = env.physics_layout
    extra = 7 * layout["nmocap"] if spec.domain == "metaworld" else 0
    assert env.physics_state().shape == (layout["nq"] + layout["nv"] + extra,)

    def run(seed):
        obs = [env.reset(seed)]
        rng = np.random.default_rng(0)
        for _ in range(20):
            obs.append(env.step(rng.uniform(-1, 1, env.act_dim))[0])
        return np.array(obs)

    a, b, c = run(7), run(8), run(7)
    assert a.dtype == np.float32 and a.shape == (21, env.obs_dim)
    np.testing.assert_array_equal(a, c)
    assert not np.array_equal(a, b)


@pytest.mark.parametrize("name", ["walker", "cheetah"])
def test_the_direct_step_equals_dm_controls_step_bit_for_bit(name):
    fast, slow, before = make_env(name), make_env(name), make_env(name)
    assert fast._direct is not None and before._direct is not None
    slow._direct = None  # dm_control's own Environment.step and named indexing
    before._direct.through_dm_control = True  # the direct step of before: physics.step, rewards.tolerance
    rng = np.random.default_rng(1)
    for seed in (0, 5):
        np.testing.assert_array_equal(fast.reset(seed), slow.reset(seed))
        before.reset(seed)
        for _ in range(fast.spec.episode_length):
            action = rng.uniform(-1.2, 1.2, fast.act_dim)  # beyond the bounds too: the simulator clamps
            (a, ra, _), (b, rb, _), (c, rc, _) = fast.step(action), slow.step(action), before.step(action)
            assert a.dtype == b.dtype == np.float32 and a.tobytes() == b.tobytes() == c.tobytes() and ra == rb == rc
        np.testing.assert_array_equal(fast.physics_state(), slow.physics_state())


@pytest.mark.parametrize("name", ["walker", "cheetah"])
def test_the_direct_step_refuses_an_invalid_physics_state_as_dm_control_does(name):
    """A state MuJoCo warns about (here an infinite velocity: its accelerations go bad) raises
    dm_control's PhysicsError with dm_control's message on both paths."""
    from dm_control.rl.control import PhysicsError

    messages = []
    for direct in (True, False):
        env = make_env(name)
        if not direct:
            env._direct = None
        env.reset(0)
        env._env.physics.data.qvel[0] = np.inf
        with pytest.raises(PhysicsError) as raised:
            env.step(np.zeros(env.act_dim))
        messages.append(str(raised.value))
    assert messages[0] == messages[1] and "Physics state is invalid" in messages[0]


def test_dmc_keys_keep_dm_controls_order_not_sorted():
    env = make_env("walker")
    assert env.obs_keys == ["orientations[14]", "height[1]", "velocity[9]"]
    assert env.obs_keys != sorted(env.obs_keys)


def test_dmc_physics_state_reproduces_the_observation():
    env = make_env("walker")
    env.reset(3)
    for _ in range(30):
        obs, _, _ = env.step(np.full(env.act_dim, 0.3))
    state = env.physics_state()
    env.reset(99)
    physics = env._env.physics
    nq = env.physics_layout["nq"]
    with physics.reset_context():
        physics.data.qpos[:] = state[:nq]
        physics.data.qvel[:] = state[nq:]
    np.testing.assert_allclose(env._flat(env._env.task.get_observation(physics)), obs, rtol=1e-5, atol=1e-5)


@pytest.mark.slow
def test_metaworld_physics_state_reproduces_the_hand_and_object():
    env = make_env("door-open")
    env.reset(3)
    for _ in range(30):
        obs, _, _ = env.step(np.array([0.5, -0.2, 0.1, 0.0]))
    state = env.physics_state()
    layout = env.physics_layout
    env.reset(3)  # the episode's seed places the door in the model; the state does the rest
    mw = env.unwrapped
    nq, nv, nm = layout["nq"], layout["nv"], layout["nmocap"]
    mw.data.qpos[:] = state[:nq]
    mw.data.qvel[:] = state[nq:nq + nv]
    mw.data.mocap_pos[:] = state[nq + nv:nq + nv + 3 * nm].reshape(nm, 3)
    mw.data.mocap_quat[:] = state[nq + nv + 3 * nm:].reshape(nm, 4)
    mujoco.mj_forward(mw.model, mw.data)
    # The first 18 entries are the current hand, gripper and object poses (the rest: previous frame, goal).
    np.testing.assert_allclose(mw._get_curr_obs_combined_no_goal(), obs[:18], rtol=1e-5, atol=1e-5)
