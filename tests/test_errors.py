"""Bad input gets a clear error that names the value, and never corrupts the physics state."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import mjarl  # noqa: F401
from mjarl import suite
from mjarl.cli import main
from mjarl.sim.core import EpisodeStart, WorldBatch
from mjarl.sim.vehicle import ControllerConfig


def test_unknown_domain_lists_the_available_ones():
    with pytest.raises(ValueError, match=r"unknown domain 'city'.*\['highway'\]"):
        suite.load("city", "attack_17_30")


def test_unknown_task_lists_the_available_ones():
    with pytest.raises(ValueError, match=r"unknown task 'attack'.*attack_17_30.*follow_scripted"):
        suite.load("highway", "attack")


def test_unknown_task_kwarg_is_named():
    with pytest.raises(ValueError, match=r"unknown task_kwargs \['lead_speed'\]"):
        suite.load("highway", "attack_17_30", task_kwargs={"lead_speed": (1, 2)})


@pytest.mark.parametrize("friction", [0.0, -0.1, 2.5, float("nan")])
def test_friction_outside_0_2_is_rejected(friction):
    with pytest.raises(ValueError, match=r"road friction must be in \(0, 2\]"):
        suite.load("highway", "attack_17_30", task_kwargs={"friction_values": (0.5, friction)})
    spec = suite.get_spec("highway", "attack_17_30")
    worlds = WorldBatch(spec, 1)
    with pytest.raises(ValueError, match="road friction"):
        worlds.reset([0], EpisodeStart(np.array([friction]), np.array([20.0]), np.array([40.0])))


@pytest.mark.parametrize("speeds,message", [((30.0, 17.0), "min < max"), ((20.0, 20.0), "min < max"),
                                            ((-5.0, 20.0), r"within \[0.0, 45.0\]"),
                                            ((10.0, 60.0), r"within \[0.0, 45.0\]")])
def test_bad_speed_range_is_rejected(speeds, message):
    with pytest.raises(ValueError, match=rf"lead_speed_mps.*{message}"):
        suite.load("highway", "attack_17_30", task_kwargs={"lead_speed_mps": speeds})
    with pytest.raises(ValueError, match="lead_speed_mps"):
        gym.make("mjarl/highway-attack_17_30-v0", lead_speed_mps=speeds)


def test_wrong_action_shape_is_rejected():
    env = suite.load("highway", "attack_17_30", task_kwargs={"random": 0})
    env.reset()
    with pytest.raises(ValueError, match=r"shape \(1,\) or \(1, 1\), got \(3,\)"):
        env.step(np.zeros(3))
    genv = gym.make("mjarl/highway-attack_17_30-v0").unwrapped
    genv.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(1,\), got \(2,\)"):
        genv.step(np.zeros(2, np.float32))
    venv = gym.make_vec("mjarl/highway-attack_17_30-v0", num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 1\), got \(2, 1\)"):
        venv.step(np.zeros((2, 1)))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nan_or_inf_action_leaves_the_state_untouched(bad):
    env = suite.load("highway", "attack_17_30", task_kwargs={"random": 0})
    env.reset()
    for _ in range(10):
        env.step([-1.0])
    before = env.physics.get_state().copy()
    model_before = (env.physics.model.dof_frictionloss.copy(), env.physics.data.ctrl.copy())
    with pytest.raises(ValueError, match=r"must be finite, got \[(nan|inf|-inf)\]"):
        env.step([bad])
    assert np.array_equal(env.physics.get_state(), before)
    assert np.array_equal(env.physics.model.dof_frictionloss, model_before[0])
    assert np.array_equal(env.physics.data.ctrl, model_before[1])
    assert np.isfinite(env.step([0.0]).reward), "the episode goes on after the refused action"

    genv = gym.make("mjarl/highway-follow_scripted-v0").unwrapped
    genv.reset(seed=0)
    qpos = genv.arena.worlds.sim.qpos.copy()
    with pytest.raises(ValueError, match="must be finite"):
        genv.step(np.array([bad], np.float32))
    assert np.array_equal(genv.arena.worlds.sim.qpos, qpos)


def test_bad_controller_and_spec_values():
    spec = suite.get_spec("highway", "attack_17_30")
    with pytest.raises(ValueError, match="physics_timestep_s=0.003 must divide control_timestep_s=0.04"):
        dataclasses.replace(spec, physics_timestep_s=0.003)
    with pytest.raises(ValueError, match=r"lead_accel_mps2 must allow braking and accelerating.*\[1.0, 2.0\]"):
        dataclasses.replace(spec, lead_accel_mps2=(1.0, 2.0))
    with pytest.raises(ValueError, match="agent must be one of"):
        dataclasses.replace(spec, agent="pedestrian")
    with pytest.raises(ValueError, match=r"brakes must be one of \('locking', 'abs'\), got 'drum'"):
        dataclasses.replace(spec, brakes="drum")
    with pytest.raises(ValueError, match=r"abs_grip_fraction must be in \(0, 1\], got 1.5"):
        ControllerConfig(abs_grip_fraction=1.5)
    with pytest.raises(ValueError, match="num_worlds must be a positive integer, got 0"):
        WorldBatch(spec, 0)
    with pytest.raises(ValueError, match=r"unknown follower 'nope'; use one of \['il', 'reference', 'rl', 'weak'\]"):
        suite.load("highway", "attack_17_30", task_kwargs={"follower": "nope"})


def test_cli_reports_bad_input_without_a_traceback(capsys):
    assert main(["drive", "highway/attack", "--seconds", "1"]) == 2
    assert "unknown task 'attack'" in capsys.readouterr().err
    assert main(["drive", "highway/attack_17_30", "--seconds", "-1"]) == 2
    assert "--seconds must be a positive number, got -1.0" in capsys.readouterr().err
