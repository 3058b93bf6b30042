"""The core's definitions against their specification: headway, reward, lead limits, controller."""

import numpy as np
import pytest
from conftest import make_worlds

from mjarl import suite
from mjarl.sim.core import HEADWAY_MAX_S, HEADWAY_SPEED_FLOOR_MPS, Observation, headway, limit_lead_accel, reward
from mjarl.sim.vehicle import ControllerConfig, apply_controller, load_highway


def test_headway_is_gap_over_speed_and_sane_near_standstill():
    gap = np.array([40.0, 40.0, -0.5, 10.0, 1e6, 10.0])
    speed = np.array([20.0, 0.0, 20.0, -3.0, 20.0, 0.2])
    th = headway(gap, speed)
    assert th[0] == 2.0
    assert th[1] == 40.0 / HEADWAY_SPEED_FLOOR_MPS, "stopped follower: gap over the speed floor"
    assert th[3] == th[5] == 10.0 / HEADWAY_SPEED_FLOOR_MPS, "reversing or crawling: the same floor"
    assert th[2] == 0.0, "overlapping bumpers: no headway left"
    assert th[4] == HEADWAY_MAX_S


def _obs(th, a_f=0.0, collision=False):
    n = len(th)
    z = np.zeros(n)
    return Observation(z + 20, z + a_f, z, np.asarray(th) * 20, np.asarray(th, float), z + 20, z, z + 0.7,
                       np.full(n, collision))


def test_adversary_reward_is_capped_inverse_headway():
    spec = suite.get_spec("highway", "attack_17_30")
    np.testing.assert_allclose(reward(spec, _obs([2.0, 0.5, 0.001, 0.0])), [0.5, 2.0, 100.0, 100.0])


def test_follower_reward_peaks_at_target_and_penalises_collision_and_harshness():
    spec = suite.get_spec("highway", "follow_scripted")
    r = reward(spec, _obs([1.0, 1.5, 2.0, 2.5, 4.0]))
    assert np.argmax(r) == 2 and r[2] == 1.0
    assert reward(spec, _obs([2.0], a_f=5.0))[0] == pytest.approx(1.0 - 0.25)
    assert reward(spec, _obs([2.0], collision=True))[0] == pytest.approx(-9.0)


def test_lead_limits_clip_acceleration_and_keep_speed_in_range():
    spec = suite.get_spec("highway", "attack_17_30")  # [17, 30] m/s, [-6, 2] m/s^2
    a = limit_lead_accel(spec, np.array([-9.0, 5.0, -6.0, 2.0, -6.0]), np.array([25.0, 25.0, 17.1, 29.98, 17.0]))
    np.testing.assert_allclose(a, [-6.0, 2.0, -2.5, 0.5, 0.0])


def test_lead_never_leaves_its_speed_range_under_full_commands():
    """Commanding -6 then +2 for long: the lead settles on the range ends, its position stays continuous."""
    spec = suite.get_spec("highway", "attack_17_30")
    worlds = make_worlds(spec, [1.0], 20.0)
    lead = worlds.highway.lead
    speeds, xs = [], []
    for k in range(600):
        obs = worlds.step([-6.0 if k < 300 else 2.0], [0.0])
        speeds.append(obs.lead_speed_mps[0])
        xs.append(worlds.sim.qpos[0, lead.qpos_x])
    speeds = np.array(speeds)
    assert speeds.min() > 17.0 - 0.05 and speeds.max() < 30.0 + 0.05
    assert speeds[299] == pytest.approx(17.0, abs=0.05) and speeds[-1] == pytest.approx(30.0, abs=0.05)
    assert np.max(np.diff(xs)) < 30.1 * 0.04 + 1e-6, "no jumps: speed limits act through acceleration"


def test_controller_writes_drive_torque_or_split_brake_friction():
    hm = load_highway()
    car = hm.follower
    ctrl = np.zeros((2, hm.model.nu))
    friction = np.zeros((2, hm.model.nv))
    config = ControllerConfig()
    applied = apply_controller(car, np.array([2.0, -20.0]), ctrl, friction, config)
    assert applied.tolist() == [2.0, -config.max_decel_mps2]
    np.testing.assert_allclose(ctrl[0, car.actuators], car.effective_mass_kg * 2.0 * car.wheel_radius_m / 4)
    assert np.all(friction[0] == 0) and np.all(ctrl[1] == 0)
    brake = friction[1, car.wheel_qvel]
    total = car.effective_mass_kg * config.max_decel_mps2 * car.wheel_radius_m
    assert brake.sum() == pytest.approx(total) and brake[:2].sum() == pytest.approx(0.6 * total)
    assert np.all(friction[1, hm.lead.wheel_qvel] == 0), "only the addressed car's wheels"
    assert car.effective_mass_kg == pytest.approx(1500 + 4 * 0.4 * 25 * 0.3**2 / 0.3**2)


def test_anti_lock_brakes_hold_each_tyre_below_its_grip():
    """brakes = "abs": each wheel's brake torque is at most 98 % of mu N R (N: static load plus load
    transfer at the deceleration reached) plus what decelerates the wheel; gentle braking is untouched."""
    hm = load_highway()
    car = hm.follower
    assert car.static_wheel_load_n.sum() == pytest.approx(car.mass_kg * 9.81)
    assert car.static_wheel_load_n == pytest.approx(np.full(4, car.mass_kg * 9.81 / 4)), "centred: equal loads"
    height = car.load_transfer_n_per_mps2 * 2 * 2.8 / car.mass_kg  # m h / L per axle, wheelbase 2.8 m
    assert height == pytest.approx((1400 * 0.55 + 100 * 0.3) / 1500), "centre of mass height above the road"
    config = ControllerConfig()
    mu = np.array([[0.4] * 4, [1.0] * 4])
    locking, anti_lock = (np.zeros((2, hm.model.nv)) for _ in range(2))
    ctrl = np.zeros((2, hm.model.nu))
    apply_controller(car, np.array([-9.0, -2.0]), ctrl, locking, config)
    apply_controller(car, np.array([-9.0, -2.0]), ctrl, anti_lock, config, abs_friction=mu)
    decel = 0.98 * 0.4 * 9.81
    load = car.static_wheel_load_n + np.array([1, 1, -1, -1]) * car.load_transfer_n_per_mps2 * decel
    limit = 0.98 * 0.4 * load * car.wheel_radius_m + car.wheel_inertia_kgm2 * decel / car.wheel_radius_m
    np.testing.assert_allclose(anti_lock[0, car.wheel_qvel], limit)
    assert np.all(limit < locking[0, car.wheel_qvel]), "at mu 0.4 the -9 m/s^2 request would lock every wheel"
    assert np.array_equal(anti_lock[1], locking[1]), "-2 m/s^2 on mu 1.0 is far inside the grip"


def test_every_model_element_is_named():
    """House rule 1: bodies, joints, geoms, sites, actuators, pairs, sensors, lights, cameras, materials
    and textures all carry names (ids are resolved by name, never hard-coded)."""
    import mujoco

    model = load_highway().model
    counts = {mujoco.mjtObj.mjOBJ_JOINT: model.njnt, mujoco.mjtObj.mjOBJ_GEOM: model.ngeom,
              mujoco.mjtObj.mjOBJ_SITE: model.nsite, mujoco.mjtObj.mjOBJ_ACTUATOR: model.nu,
              mujoco.mjtObj.mjOBJ_PAIR: model.npair, mujoco.mjtObj.mjOBJ_SENSOR: model.nsensor,
              mujoco.mjtObj.mjOBJ_LIGHT: model.nlight, mujoco.mjtObj.mjOBJ_CAMERA: model.ncam,
              mujoco.mjtObj.mjOBJ_MATERIAL: model.nmat, mujoco.mjtObj.mjOBJ_TEXTURE: model.ntex}
    unnamed = [(kind.name, i) for kind, n in counts.items() for i in range(n) if not mujoco.mj_id2name(model, kind, i)]
    unnamed += [("mjOBJ_BODY", i) for i in range(1, model.nbody)
                if not mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i)]
    assert not unnamed
    assert model.npair == 9 and model.nu == 8
