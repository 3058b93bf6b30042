"""Vehicle physics against physics: braking against min(request, mu g) and v^2 / (2 a), drive
acceleration against the command, long-run stability, and contacts against geometry."""

import mujoco
import numpy as np
import pytest
from conftest import brake_from_30_mps, make_worlds

from mjarl.sim.kernels import GRAVITY_MPS2, UD_SPEED_START

FRICTIONS = [0.4, 0.55, 0.7, 0.85, 1.0]


def test_full_braking_from_30_mps_matches_friction_limit(open_spec):
    """-6 m/s^2 requested from 30 m/s: decel = min(6, mu g), distance = v^2 / (2 decel), within 5 %.
    One batch, five worlds: each world brakes by its own road friction."""
    mean_decel, distance, final_speed, _, worlds = brake_from_30_mps(open_spec, FRICTIONS)
    tyres = worlds.sim.pair_friction[:, worlds.highway.follower.tyre_pairs, 0]
    assert np.allclose(tyres, np.array(FRICTIONS)[:, None]), "each world's tyres carry its own road friction"
    assert np.all(np.abs(final_speed) < 1e-3), "every car is at a standstill, held by its brakes"
    expected_decel = np.minimum(6.0, np.array(FRICTIONS) * GRAVITY_MPS2)
    expected_distance = 30.0**2 / (2 * expected_decel)
    print("decel", mean_decel, "expected", expected_decel)
    print("distance", distance, "expected", expected_distance)
    np.testing.assert_allclose(mean_decel, expected_decel, rtol=0.05)
    np.testing.assert_allclose(distance, expected_distance, rtol=0.05)
    assert np.all(np.diff(distance[:3]) < 0), "higher friction stops shorter while friction-limited"


@pytest.mark.parametrize("speed_mps", [12.0, 35.0])
def test_drive_acceleration_follows_command(open_spec, speed_mps):
    """+2 m/s^2 is achieved within 5 % at mu 0.4 and 1.0 (drive needs 0.2 g, well within grip)."""
    worlds = make_worlds(open_spec, [0.4, 1.0], speed_mps)
    accels = np.array([worlds.step(np.zeros(2), np.full(2, 2.0)).follower_accel_mps2 for _ in range(25)])
    achieved = (worlds.observe().follower_speed_mps - speed_mps) / (25 * open_spec.control_timestep_s)
    print(f"+2 m/s^2 at {speed_mps} m/s, mu 0.4 / 1.0: achieved {achieved}")
    np.testing.assert_allclose(achieved, 2.0, rtol=0.05)
    np.testing.assert_allclose(accels[5:], 2.0, rtol=0.05)


def _yaw_and_lateral(worlds):
    batch = worlds.batch
    out = []
    for i in range(worlds.num_worlds):
        data = batch.get_data(i)
        model = batch.get_model(i)
        mujoco.mj_kinematics(model, data)
        for car in ("follower", "lead"):
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{car}/chassis")
            w, x, y, z = data.xquat[body]
            yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
            out.append((abs(yaw), abs(data.xpos[body, 1])))
    return np.array(out)


@pytest.mark.slow
def test_300s_cruise_and_random_commands_are_stable(open_spec):
    """At mu 0.4: 300 s at 35 m/s (world 0) and 300 s of random commands in [-6, 2] (world 1): no
    MuJoCo warnings, no sideways or yaw drift, chassis height steady within 1 cm."""
    worlds = make_worlds(open_spec, [0.4, 0.4], [35.0, 25.0], gap_m=200.0)
    rng = np.random.default_rng(0)
    fol, lead = worlds.highway.follower, worlds.highway.lead
    heights = []
    random_cmd = np.zeros(2)
    for k in range(7500):
        if k % 25 == 0:  # a new random command every second, for both cars of world 1
            random_cmd = rng.uniform(-6.0, 2.0, size=2)
        obs = worlds.step([0.0, random_cmd[0]], [0.0, random_cmd[1]])
        # a car that has slowed below 5 m/s gets a random positive command, so it keeps moving
        if obs.lead_speed_mps[1] < 5 or obs.follower_speed_mps[1] < 5:
            random_cmd = np.where([obs.lead_speed_mps[1] < 5, obs.follower_speed_mps[1] < 5],
                                  rng.uniform(0.5, 2.0, 2), random_cmd)
        heights.append(worlds.sim.qpos[:, [fol.qpos_z, lead.qpos_z]].copy())
        assert not obs.collision.any()
    heights = np.array(heights)
    print("chassis height range (m), [world, car]:", np.ptp(heights, axis=0), "warnings:", worlds.warning_counts())
    assert worlds.warning_counts().tolist() == [0, 0]
    assert np.ptp(heights, axis=0).max() < 0.01, f"chassis height range {np.ptp(heights, axis=0)} m"
    assert np.isclose(obs.follower_speed_mps[0], 35.0, atol=1e-3), "cruise holds its speed"
    travelled = worlds.sim.qpos[0, fol.qpos_x]
    assert travelled == pytest.approx(35.0 * 300.0, rel=1e-3)
    drift = _yaw_and_lateral(worlds)
    assert drift.max() < 1e-9, f"yaw (rad) and lateral offset (m): {drift}"


def test_collision_reported_within_one_control_step_of_bumpers_meeting(open_spec):
    """A follower at 15 m/s coasting into a stopped lead: the contact sensor fires on the first or second
    control step after the bumpers meet (by geometry), with penetration <= closing speed x step."""
    worlds = make_worlds(open_spec, [0.8], [15.0], gap_m=20.0)
    worlds.sim.qvel[0, worlds.highway.lead.qvel_x] = 0.0
    worlds.sim.qvel[0, worlds.highway.lead.wheel_qvel] = 0.0
    worlds.sim.userdata[0, UD_SPEED_START["lead"]] = 0.0
    worlds.batch.forward()
    dt = open_spec.control_timestep_s
    first_overlap = first_report = None
    for k in range(1, 200):
        before = worlds.observe()
        obs = worlds.step([0.0], [0.0])
        if first_overlap is None and obs.gap_m[0] <= 0:
            first_overlap = k
            closing = -before.relative_speed_mps[0]
        if obs.collision[0]:
            first_report = k
            penetration = -obs.gap_m[0]
            break
    assert first_overlap is not None and first_report is not None
    print(f"bumpers meet in step {first_overlap}, sensor reports in step {first_report}, "
          f"penetration {penetration:.4f} m at closing speed {closing:.2f} m/s")
    assert first_report - first_overlap in (0, 1), (first_overlap, first_report)
    assert 0 <= penetration <= closing * dt + 1e-9
    assert first_overlap * dt == pytest.approx(20.0 / 15.0, abs=dt + 1e-9), "coasting at constant speed"
