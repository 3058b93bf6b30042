"""Longer physics steps against the physics evidence: for each brakes setting (TaskSpec.brakes) and MuJoCo
timestep (substeps of the 40 ms control step), full braking from 30 m/s against min(6, mu g) and
v^2 / (2 a), braking at 90 % of mu g (tyres gripping), +2 m/s^2 drive, 300 s of random commands at
mu 0.4, the rear-end contact report, and two rates as ratios to the first row of the same run: control
steps per second on the braking run (5 worlds, Python included) and physics alone (`Batch.step` of 64
cruising worlds, one thread).

    python benchmarks/physics_settings.py [--brakes locking abs] [--timesteps-ms 5 10 20 40]
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from conftest import brake_from_30_mps, make_worlds  # noqa: E402

from mjarl import suite  # noqa: E402
from mjarl.sim.kernels import GRAVITY_MPS2, UD_SPEED_START  # noqa: E402

FRICTIONS = np.array([0.4, 0.55, 0.7, 0.85, 1.0])


def full_braking(spec):
    """-6 m/s^2 from 30 m/s: % errors of mean decel (30 -> 1 m/s) and of distance, and steps per second."""
    mean_decel, distance, _, seconds, _ = brake_from_30_mps(spec, FRICTIONS)
    decel = np.minimum(6.0, FRICTIONS * GRAVITY_MPS2)
    return 100 * (mean_decel / decel - 1), 100 * (distance / (900 / (2 * decel)) - 1), 399 * len(FRICTIONS) / seconds


def gripping_braking(spec):
    """90 % of mu g requested at mu 0.4 / 0.55 / 0.7: % error of the deceleration over 1.6 s."""
    mu = FRICTIONS[:3]
    worlds = make_worlds(spec, mu, 30.0)
    speeds = [worlds.step(np.zeros(3), -0.9 * mu * GRAVITY_MPS2).follower_speed_mps.copy() for _ in range(50)]
    decel = (speeds[5] - speeds[45]) / (40 * spec.control_timestep_s)
    return 100 * (decel / (0.9 * mu * GRAVITY_MPS2) - 1)


def drive(spec):
    """+2 m/s^2 for 1 s at 12 m/s, mu 0.4: % error."""
    worlds = make_worlds(spec, [0.4], 12.0)
    for _ in range(25):
        worlds.step([0.0], [2.0])
    return 100 * ((worlds.observe().follower_speed_mps[0] - 12.0) / (25 * spec.control_timestep_s) / 2.0 - 1)


def random_300s(spec, seconds: float = 300.0):
    """Random commands in [-6, 2] for both cars, 300 s at mu 0.4: MuJoCo warnings, chassis height range."""
    worlds = make_worlds(spec, [0.4], [25.0], gap_m=200.0)
    cars = [worlds.highway.follower.qpos_z, worlds.highway.lead.qpos_z]
    rng, cmd, heights = np.random.default_rng(0), np.zeros(2), []
    for k in range(int(round(seconds / spec.control_timestep_s))):
        if k % 25 == 0:
            cmd = rng.uniform(-6.0, 2.0, 2)
        obs = worlds.step([cmd[0]], [cmd[1]])
        slow = np.array([obs.lead_speed_mps[0], obs.follower_speed_mps[0]]) < 5
        cmd = np.where(slow, rng.uniform(0.5, 2.0, 2), cmd)
        heights.append(worlds.sim.qpos[0, cars].copy())
    return int(worlds.warning_counts().sum()), float(np.ptp(np.array(heights), axis=0).max())


def collision(spec):
    """A follower coasting at 15 m/s into a stopped lead 20 m ahead (tests/test_physics.py): control steps
    from the bumpers' overlap to the sensor's report, and the penetration then over closing speed x step."""
    worlds = make_worlds(spec, [0.8], [15.0], gap_m=20.0)
    worlds.sim.qvel[0, worlds.highway.lead.qvel_x] = 0.0
    worlds.sim.qvel[0, worlds.highway.lead.wheel_qvel] = 0.0
    worlds.sim.userdata[0, UD_SPEED_START["lead"]] = 0.0
    worlds.batch.forward()
    overlap = None
    for k in range(1, 200):
        obs = worlds.step([0.0], [0.0])
        overlap = overlap or (k if obs.gap_m[0] <= 0 else None)
        if obs.collision[0]:
            return k - overlap, -obs.gap_m[0] / (15.0 * spec.control_timestep_s)
    return None, None


def physics_rate(spec, num_worlds=64, steps=200):
    """Control steps per second of `Batch.step` alone, `num_worlds` worlds cruising at 25 m/s."""
    worlds = make_worlds(spec, np.full(num_worlds, 0.7), 25.0)
    worlds.step(np.zeros(num_worlds), np.zeros(num_worlds))
    start = time.perf_counter()
    for _ in range(steps):
        worlds.batch.step(nstep=spec.substeps)
    return steps * num_worlds / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps-ms", type=float, nargs="+", default=[5, 10, 20, 40])
    parser.add_argument("--brakes", nargs="+", default=["locking"], choices=["locking", "abs"])
    parser.add_argument("--smoke", action="store_true", help="abs at 40 ms only, a 10 s random drive (CI)")
    args = parser.parse_args(argv)
    random_s, rate_steps = 300.0, 200
    if args.smoke:
        args.timesteps_ms, args.brakes, random_s, rate_steps = [40.0], ["abs"], 10.0, 10
    base = dataclasses.replace(suite.get_spec("highway", "attack_17_30"), lead_speed_mps=(0.0, 45.0))
    print("full braking -6 m/s^2 errors in % at mu", FRICTIONS.tolist(), "(tolerance 5 %)")
    first = None
    for brakes in args.brakes:
        for ms in args.timesteps_ms:
            spec = dataclasses.replace(base, physics_timestep_s=ms / 1000, brakes=brakes)
            decel, distance, rate = full_braking(spec)
            warnings, height = random_300s(spec, random_s)
            late, depth = collision(spec)
            physics = physics_rate(spec, steps=rate_steps)
            first = first or (rate, physics)
            print(f"{brakes} {ms:g} ms ({spec.substeps} substeps): decel {np.round(decel, 1).tolist()} distance "
                  f"{np.round(distance, 1).tolist()} | 0.9 mu g {np.round(gripping_braking(spec), 2).tolist()} | "
                  f"+2 m/s^2 {drive(spec):+.2f} | {random_s:g} s: {warnings} warnings, "
                  f"height range {height * 1000:.1f} mm | "
                  f"collision reported {late} steps after overlap, penetration {depth:.2f} x closing x step | "
                  f"braking run {rate:,.0f} steps/s = {rate / first[0]:.2f}x, "
                  f"physics {physics:,.0f} world-steps/s = {physics / first[1]:.2f}x", flush=True)


if __name__ == "__main__":
    main()
