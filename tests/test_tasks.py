"""Every registered task, through dm_control and gymnasium: specs, finite values, episode length,
determinism by seed, and the dm_control view equal to the batched core bit for bit."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mjarl  # noqa: F401  (registers the gymnasium ids)
from mjarl import suite
from mjarl.agents import controllers
from mjarl.envs.gym_env import env_id
from mjarl.episodes.arena import Arena
from mjarl.sim.spec import DEFAULT_PHYSICS, PHYSICS

OBS_KEYS = ["v_f", "a_f", "v_rel", "t_h", "x_rel", "v_lead", "a_lead", "friction", "collision"]


def _wiggle(k):
    """A deterministic action sequence that brakes and accelerates."""
    return np.array([-3.0 if (k // 50) % 2 else 1.0])


@pytest.mark.parametrize("domain,task", suite.ALL_TASKS)
def test_task_specs_and_finite_values(domain, task):
    env = suite.load(domain, task, task_kwargs={"random": 0})
    spec = env.task.spec
    action_spec = env.action_spec()
    expected = spec.lead_accel_mps2 if spec.agent == "lead" else spec.follower_accel_mps2
    assert action_spec.shape == (1,) and (action_spec.minimum[0], action_spec.maximum[0]) == expected
    assert list(env.observation_spec()) == OBS_KEYS
    ts = env.reset()
    assert spec.friction_values[0] <= ts.observation["friction"][0] <= spec.friction_values[-1]
    for k in range(300):
        ts = env.step(_wiggle(k))
        assert all(np.all(np.isfinite(v)) for v in ts.observation.values())
        assert np.isfinite(ts.reward)
    default = PHYSICS[DEFAULT_PHYSICS]
    assert env.physics.timestep() == spec.physics_timestep_s == default["physics_timestep_s"]
    assert spec.brakes == default["brakes"], "tasks/highway.toml's default physics is the named default"
    assert env.control_timestep() == pytest.approx(0.04)


def test_tags_cover_the_paper_tasks():
    assert len(suite.PAPER_TASKS) == 4
    ranges = {suite.get_spec(d, t).lead_speed_mps for d, t in suite.PAPER_TASKS}
    assert ranges == {(17.0, 30.0), (12.0, 35.0), (12.0, 30.0), (17.0, 35.0)}
    assert set(suite.ADVERSARIAL_TASKS) >= set(suite.PAPER_TASKS)
    assert all(suite.get_spec(d, t).agent == "follower" for d, t in suite.FOLLOWER_TASKS)
    assert len(suite.get_spec("highway", "attack_17_30").friction_values) == 25


@pytest.mark.slow
@pytest.mark.parametrize("domain,task", suite.ALL_TASKS)
def test_full_episode_is_7500_steps_of_40ms(domain, task):
    """A benign agent (the built-in driver of its car) lasts the whole 300 s: 7500 steps."""
    env = suite.load(domain, task, task_kwargs={"random": 1})
    spec = env.task.spec
    agent = (controllers.ReferenceFollower() if spec.agent == "follower" else None)
    ts, steps = env.reset(), 0
    while not ts.last():
        if agent is None:
            action = [0.0]  # lead cruises
        else:
            action = agent.act(env.physics.observation())
        ts = env.step(action)
        steps += 1
    assert steps == 7500 and ts.discount == 1.0, "ended by the time limit, not a collision"
    assert env.physics.data.time == pytest.approx(300.0)


def test_dm_control_view_equals_batched_core_bit_for_bit():
    env = suite.load("highway", "attack_12_35", task_kwargs={"random": 11})
    arena = Arena(suite.get_spec("highway", "attack_12_35"), 1, seed=11)
    env.reset()
    arena.reset()
    for k in range(500):
        env.step(_wiggle(k))
        arena.step(_wiggle(k))
        assert np.array_equal(env.physics.data.qpos, arena.worlds.sim.qpos[0])
        assert np.array_equal(env.physics.data.qvel, arena.worlds.sim.qvel[0])


def _dm_trajectory(seed, task="follow_scripted"):
    env = suite.load("highway", task, task_kwargs={"random": seed})
    ts = env.reset()
    rows = [np.concatenate([ts.observation[k] for k in OBS_KEYS])]
    for k in range(400):
        observation = env.step(_wiggle(k)).observation
        rows.append(np.concatenate([observation[key] for key in OBS_KEYS]))
    return np.array(rows), env.physics.data.qpos.copy()


def test_same_seed_same_trajectory_through_suite_load():
    a, qa = _dm_trajectory(5)
    b, qb = _dm_trajectory(5)
    assert np.array_equal(a, b) and np.array_equal(qa, qb)
    c, _ = _dm_trajectory(6)
    assert not np.array_equal(a, c)


def _gym_trajectory(seed, id_="mjarl/highway-attack_17_30-v0"):
    env = gym.make(id_)
    obs, info = env.reset(seed=seed)
    rows, starts = [obs], (info["friction"], float(obs[0]))
    for k in range(400):
        rows.append(env.step(_wiggle(k).astype(np.float32))[0])
    return np.array(rows), starts


def test_same_seed_same_trajectory_through_gymnasium_make():
    a, start_a = _gym_trajectory(3)
    b, start_b = _gym_trajectory(3)
    assert np.array_equal(a, b) and start_a == start_b
    draws = {_gym_trajectory(s)[1] for s in range(8)}
    assert len({f for f, _ in draws}) > 1, "different seeds draw different frictions"
    assert len({v for _, v in draws}) == 8, "different seeds draw different start speeds"


@pytest.mark.parametrize("domain,task", suite.ALL_TASKS)
def test_gymnasium_env_checker_passes(domain, task):
    env = gym.make(env_id(suite.get_spec(domain, task)))
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.dtype == np.float32 and env.action_space.dtype == np.float32


def test_vector_env_matches_single_envs_and_autoresets():
    """World i of the native vector env is the single env seeded seed + i; each world is independent of
    N; with autoreset_mode="same_step" ended worlds restart in the same step."""
    n = 4
    vec = gym.make_vec("mjarl/highway-attack_17_30-v0", num_envs=n, vectorization_mode="vector_entry_point")
    assert vec.unwrapped.__class__.__name__ == "HighwayVectorEnv"
    obs, info = vec.reset(seed=9)
    single = gym.make("mjarl/highway-attack_17_30-v0")
    obs0, _ = single.reset(seed=9)
    assert np.array_equal(obs[0], obs0)
    assert np.array_equal(obs[3], single.reset(seed=12)[0]), "world i is the single env seeded seed + i"
    vec2 = gym.make_vec("mjarl/highway-attack_17_30-v0", num_envs=2, vectorization_mode="vector_entry_point")
    obs2, _ = vec2.reset(seed=9)
    assert np.array_equal(obs2, obs[:2]), "world i's draws do not depend on N"
    # End every episode by the time limit of a 10-step task.
    short = gym.make_vec("mjarl/highway-attack_17_30-v0", num_envs=2, vectorization_mode="vector_entry_point",
                         episode_s=0.4, autoreset_mode="same_step")
    short.reset(seed=1)
    for k in range(10):
        o, r, term, trunc, inf = short.step(np.zeros((2, 1), np.float32))
        if k == 9:
            assert trunc.all() and "final_obs" in inf and inf["_final_obs"].all()
            assert np.all(o[:, 3] == 2.0), "restarted worlds begin at the initial headway"
