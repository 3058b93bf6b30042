"""Compiled per-step kernels of the core: the lead's limits, the longitudinal controller and the observation,
each one loop over the worlds in one call (issue 32, item 4).

They are the only implementation: `mjarl.sim.core.apply_actions`, `observe`, `limit_lead_accel` and
`mjarl.sim.vehicle.apply_controller` call them for any number of worlds (one gym env, a `WorldBatch`, every
row of a `PhysicsPack`, the dm_control `Physics`), so a world costs one call a step instead of a hundred
numpy calls on arrays of one element.

Same bytes as the numpy code they replace (tests/test_gym_episodes.py and the goldens check it):

- every value is a chain of IEEE-754 basic operations (+, -, *, /, comparisons) in the order the numpy code
  wrote them, compiled without `fastmath` (no reassociation, no fused multiply-add); there is no sum,
  so no summation order to keep;
- numpy's `maximum`, `minimum` and `clip` on x86-64 resolve ties between +0 and -0 as `maximum`, `minimum`,
  `_clip` and `_clip_rows` do here (the second operand of a tie; `clip` keeps x when it equals a scalar
  bound but gives the bound when the bounds are arrays), which keeps the sign of a zero command, and with
  it the bytes of the commands in userdata, which a saved state holds (tests/test_sim_kernels.py).

Layouts (`tables`): per car, ints [qvel_x, qpos_x, wheel dofs x4, actuators x4, tyre pairs x4, userdata of
its speed at the step start, userdata of its command] and floats [effective mass, wheel radius, wheel
inertia, static wheel loads x4, load transfer per m/s^2, chassis x at qpos 0, half length]; car 0 is the
follower, car 1 the lead. Limits: rows of [a_min, a_max, v_min, v_max] of the lead and [a_min, a_max] of the
follower, one row for every world or one per world.
"""

from __future__ import annotations

import numpy as np

from mjarl.compiled import inline as _inline
from mjarl.compiled import jit
from mjarl.elementary import exp1

GRAVITY_MPS2 = 9.81
"""Standard gravity, m/s^2 (`mjarl.sim.vehicle` re-exports it)."""
FOLLOWER, LEAD = 0, 1
QVEL_X, QPOS_X, WHEEL_DOFS, ACTUATORS, TYRE_PAIRS, UD_SPEED, UD_CMD = 0, 1, 2, 6, 10, 14, 15
M_EFF, RADIUS, INERTIA, LOADS, TRANSFER, X0, HALF_LENGTH = 0, 1, 2, 3, 7, 8, 9
OBS_ROWS = ("follower_speed_mps", "follower_accel_mps2", "relative_speed_mps", "headway_s", "gap_m",
            "lead_speed_mps", "lead_accel_mps2", "friction")
"""The rows of `observe`'s float output, in this order (the agent's [v_f, a_f, v_rel, t_h] first)."""
HEADWAY_SPEED_FLOOR_MPS = 0.5
"""t_h = gap / max(v_f, this): keeps t_h finite and continuous for a stopped or reversing follower."""
HEADWAY_MAX_S = 100.0
"""t_h is capped here: a very slow follower far behind has headway 'plenty', not 'thousands of s'."""
INVERSE_HEADWAY_CAP = 100.0
"""The paper's reward cap: min(1/t_h, 100). (These three are `mjarl.sim.core`'s, defined here so that the
kernels that compile them in import nothing of mjarl.)"""
INVERSE_HEADWAY, HEADWAY_TRACKING = 0, 1
"""`TaskSpec.reward` as the kernels take it: its index in `mjarl.sim.spec.REWARDS`."""
UD_SPEED_START = {"follower": 0, "lead": 1}
UD_ACCEL_CMD = {"follower": 2, "lead": 3}
"""Slots of each car's controller memory in MjData.userdata (`mjarl.sim.vehicle.USERDATA_FIELDS`): its speed at
the control step's start and its commanded acceleration."""


@_inline
def maximum(a: float, b: float) -> float:
    """np.maximum(a, b) for non-NaN floats: a tie gives b."""
    return a if a > b else b


@_inline
def minimum(a: float, b: float) -> float:
    """np.minimum(a, b) for non-NaN floats: a tie gives b."""
    return a if a < b else b


@_inline
def nan_minimum(a: float, b: float) -> float:
    """np.minimum(a, b) for any floats: NaN propagating, a tie giving b."""
    return a if (a < b or np.isnan(a)) else b


@_inline
def nan_maximum(a: float, b: float) -> float:
    """np.maximum(a, b) for any floats: NaN propagating, a tie giving b."""
    return a if (a > b or np.isnan(a)) else b


@_inline
def _clip(x: float, low: float, high: float) -> float:
    """np.clip(x, low, high) for non-NaN floats and scalar bounds: a tie keeps x."""
    v = low if low > x else x
    return high if high < v else v


@_inline
def _clip_rows(x: float, low: float, high: float) -> float:
    """np.clip(x, low, high) for non-NaN floats and bounds given as arrays: a tie gives the bound."""
    v = x if x > low else low
    return v if v < high else high


@_inline
def _clip_by(per_world: bool, x: float, low: float, high: float) -> float:
    """np.clip with the bounds as the numpy code had them: arrays of one per world, or scalars."""
    return _clip_rows(x, low, high) if per_world else _clip(x, low, high)


@_inline
def _lead_limit(per_world: bool, accel: float, speed: float, a_min: float, a_max: float, v_min: float,
                v_max: float, dt: float) -> float:
    low = _clip_by(per_world, (v_min - speed) / dt, a_min, a_max)
    high = _clip_by(per_world, (v_max - speed) / dt, a_min, a_max)
    return _clip_rows(accel, low, high)  # low and high were arrays


@_inline
def _controller(i: int, car_i: np.ndarray, car_f: np.ndarray, cfg: np.ndarray, cmd: float, ctrl: np.ndarray,
                dof_frictionloss: np.ndarray, mu0: float, mu1: float, mu2: float, mu3: float,
                anti_lock: bool) -> float:
    """One car's wheel actions in world i (see `mjarl.sim.vehicle.apply_controller`); the clipped command."""
    accel = _clip(cmd, -cfg[1], cfg[0])
    radius = car_f[RADIUS]
    force = car_f[M_EFF] * accel
    drive = maximum(force, 0.0) * (radius / 4.0)
    for j in range(4):
        ctrl[i, car_i[ACTUATORS + j]] = drive
    brake = maximum(-force, 0.0) * radius
    grip = decel = inertia_term = 0.0
    if anti_lock:
        grip = cfg[2]
        decel = minimum(maximum(-accel, 0.0), grip * minimum(minimum(minimum(mu0, mu1), mu2), mu3) * GRAVITY_MPS2)
        inertia_term = (car_f[INERTIA] / radius) * decel
    for j in range(4):
        torque = brake * cfg[3 + j]
        if anti_lock:
            mu = mu0 if j == 0 else (mu1 if j == 1 else (mu2 if j == 2 else mu3))
            sign = 1.0 if j < 2 else -1.0
            load = car_f[LOADS + j] + (decel * sign) * car_f[TRANSFER]
            limit = grip * mu * maximum(load, 0.0) * radius
            limit = limit + inertia_term
            torque = minimum(torque, limit)
        dof_frictionloss[i, car_i[WHEEL_DOFS + j]] = torque
    return accel


@jit
def controller(car_i: np.ndarray, car_f: np.ndarray, cfg: np.ndarray, cmd: np.ndarray, ctrl: np.ndarray,
               dof_frictionloss: np.ndarray, tyre_mu: np.ndarray, anti_lock: bool, out: np.ndarray) -> None:
    """`mjarl.sim.vehicle.apply_controller` for one car in every world: out[i] the clipped command;
    `tyre_mu` (N, 4) each tyre's road friction, read only with `anti_lock`."""
    for i in range(cmd.shape[0]):
        if anti_lock:
            mu0, mu1, mu2, mu3 = tyre_mu[i, 0], tyre_mu[i, 1], tyre_mu[i, 2], tyre_mu[i, 3]
        else:
            mu0 = mu1 = mu2 = mu3 = 0.0
        out[i] = _controller(i, car_i, car_f, cfg, cmd[i], ctrl, dof_frictionloss, mu0, mu1, mu2, mu3, anti_lock)


@jit
def lead_limits(accel: np.ndarray, speed: np.ndarray, limits: np.ndarray, per_world: bool, dt: float,
                out: np.ndarray) -> None:
    """`mjarl.sim.core.limit_lead_accel` in every world (`limits`: one row, or with `per_world` one per world)."""
    for i in range(accel.shape[0]):
        r = i if per_world else 0
        out[i] = _lead_limit(per_world, accel[i], speed[i], limits[r, 0], limits[r, 1], limits[r, 2], limits[r, 3],
                             dt)


@jit
def apply_commands(qvel: np.ndarray, ctrl: np.ndarray, userdata: np.ndarray, dof_frictionloss: np.ndarray,
                   pair_friction: np.ndarray, limits: np.ndarray, per_world: bool, dt: float, cars_i: np.ndarray,
                   cars_f: np.ndarray, cfg: np.ndarray, anti_lock: bool, lead_cmd: np.ndarray,
                   follower_cmd: np.ndarray) -> None:
    """`mjarl.sim.core.apply_actions` in every world: limit both commands, keep them and both speeds at
    the step start in userdata, and write both cars' wheel actions (`limits`: one row, or with
    `per_world` one per world). The arguments fixed for given worlds come first (`core.bound_kernels`)."""
    for i in range(lead_cmd.shape[0]):
        r = i if per_world else 0
        lead_speed = qvel[i, cars_i[LEAD, QVEL_X]]
        cmds = (_lead_limit(per_world, lead_cmd[i], lead_speed, limits[r, 0], limits[r, 1], limits[r, 2],
                            limits[r, 3], dt),
                _clip_by(per_world, follower_cmd[i], limits[r, 4], limits[r, 5]))
        for car in (LEAD, FOLLOWER):
            car_i, car_f = cars_i[car], cars_f[car]
            userdata[i, car_i[UD_SPEED]] = qvel[i, car_i[QVEL_X]]
            p = TYRE_PAIRS
            userdata[i, car_i[UD_CMD]] = _controller(
                i, car_i, car_f, cfg, cmds[0] if car == LEAD else cmds[1], ctrl, dof_frictionloss,
                pair_friction[i, car_i[p], 0], pair_friction[i, car_i[p + 1], 0],
                pair_friction[i, car_i[p + 2], 0], pair_friction[i, car_i[p + 3], 0], anti_lock)


@jit
def observe(qpos: np.ndarray, qvel: np.ndarray, userdata: np.ndarray, sensordata: np.ndarray,
            pair_friction: np.ndarray, cars_i: np.ndarray, cars_f: np.ndarray, sensor: int, dt: float,
            out: np.ndarray, collision: np.ndarray) -> None:
    """`mjarl.sim.core.observe` in every world: out (8, N) in `OBS_ROWS` order, collision (N,)."""
    for i in range(qpos.shape[0]):
        _observe(i, qpos, qvel, userdata, sensordata, pair_friction, cars_i, cars_f, sensor, dt, out, collision)


@_inline
def _observe(i: int, qpos: np.ndarray, qvel: np.ndarray, userdata: np.ndarray, sensordata: np.ndarray,
             pair_friction: np.ndarray, cars_i: np.ndarray, cars_f: np.ndarray, sensor: int, dt: float,
             out: np.ndarray, collision: np.ndarray) -> None:
    fol_i, fol_f, lead_i, lead_f = cars_i[FOLLOWER], cars_f[FOLLOWER], cars_i[LEAD], cars_f[LEAD]
    v_f = qvel[i, fol_i[QVEL_X]]
    v_l = qvel[i, lead_i[QVEL_X]]
    x_f = fol_f[X0] + qpos[i, fol_i[QPOS_X]]
    x_l = lead_f[X0] + qpos[i, lead_i[QPOS_X]]
    gap = (x_l - lead_f[HALF_LENGTH]) - (x_f + fol_f[HALF_LENGTH])
    out[0, i] = v_f
    out[1, i] = (v_f - userdata[i, fol_i[UD_SPEED]]) / dt
    out[2, i] = v_l - v_f
    out[3, i] = minimum(maximum(gap, 0.0) / maximum(v_f, HEADWAY_SPEED_FLOOR_MPS), HEADWAY_MAX_S)
    out[4, i] = gap
    out[5, i] = v_l
    out[6, i] = (v_l - userdata[i, lead_i[UD_SPEED]]) / dt
    out[7, i] = pair_friction[i, lead_i[TYRE_PAIRS], 0]
    collision[i] = sensordata[i, sensor] > 0


@jit
def guard(accel: np.ndarray, failed: np.ndarray, clipped: np.ndarray, low: float, high: float, fallback: float,
          count_clips: bool) -> None:
    """`mjarl.agents.followers.GuardedFollower.check` in every world: a non-finite command is the world's
    failure (`failed`) and becomes `fallback`; with `count_clips`, a command outside [low, high] counts."""
    for i in range(accel.shape[0]):
        a = accel[i]
        if not np.isfinite(a):
            failed[i] = True
            a = fallback
            accel[i] = a
        if count_clips and (a < low or a > high):
            clipped[i] += 1


@jit
def end_step(qpos: np.ndarray, qvel: np.ndarray, userdata: np.ndarray, sensordata: np.ndarray,
             pair_friction: np.ndarray, cars_i: np.ndarray, cars_f: np.ndarray, sensor: int, dt: float,
             episode_step: np.ndarray, task_i: np.ndarray, target_s: np.ndarray, failed: np.ndarray,
             rows: np.ndarray, flags: np.ndarray) -> None:
    """`mjarl.episodes.arena.Arena.end_step` in every world, in one call (the arguments fixed for given worlds
    first, as `observe`'s, `core.bound_kernels`): the observation (`observe`: rows
    0-7, collision in flags[0]); the episode step advances; terminated (flags[1]) on a collision or a
    failure of the follower under test (`failed`: one per world, or fewer, the rest not failed), truncated
    (flags[2]) at the time limit otherwise; both commands as the controller applied them (rows 8 the lead's,
    9 the follower's) and the task's reward (row 10, as `rewards`). Each world's task settings are its own
    (`task_i` (2, N): episode steps and reward kind; `target_s` (N,): the reward's target headway), so that
    one call ends the step of several arenas' worlds (`mjarl.episodes.arena.ArenaPack`)."""
    values, outcome = rows[:8], rows[8:]
    for i in range(qpos.shape[0]):
        _observe(i, qpos, qvel, userdata, sensordata, pair_friction, cars_i, cars_f, sensor, dt, values, flags[0])
        episode_step[i] += 1
        collision = flags[0, i]
        ended = collision or (i < failed.shape[0] and failed[i])
        flags[1, i] = ended
        flags[2, i] = episode_step[i] >= task_i[0, i] and not ended
        outcome[0, i] = userdata[i, cars_i[LEAD, UD_CMD]]
        outcome[1, i] = userdata[i, cars_i[FOLLOWER, UD_CMD]]
        outcome[2, i] = _reward(task_i[1, i], values[3, i], values[1, i], collision, target_s[i])


@jit
def rewards(reward_kind: int, headway_s: np.ndarray, follower_accel_mps2: np.ndarray, collision: np.ndarray,
            target_s: float, out: np.ndarray) -> None:
    """`mjarl.sim.core.reward` in every world (`reward_kind`: INVERSE_HEADWAY or HEADWAY_TRACKING)."""
    for i in range(headway_s.shape[0]):
        out[i] = _reward(reward_kind, headway_s[i], follower_accel_mps2[i], collision[i], target_s)


@_inline
def _reward(kind: int, headway_s: float, follower_accel_mps2: float, collision: bool, target_s: float) -> float:
    """inverse_headway (kind 0, the paper's adversary): min(1 / max(t_h, 1 / cap), cap), as numpy's
    `minimum` and `maximum` give it (a NaN stays NaN; t_h = 1 / cap is a tie of equal values).
    headway_tracking (kind 1, a follower): exp(-((t_h - target) / 0.5)^2) - 0.01 a_f^2 - 10 collision, in
    numpy's order, with `mjarl.elementary.exp1`: numpy's exp is chosen per CPU (AVX-512, AVX2 and its scalar
    loop differ in the last bits), this one is not."""
    if kind == INVERSE_HEADWAY:
        if np.isnan(headway_s):
            return headway_s
        return minimum(1.0 / maximum(headway_s, 1.0 / INVERSE_HEADWAY_CAP), INVERSE_HEADWAY_CAP)
    z = (headway_s - target_s) / 0.5
    return (exp1(-(z * z)) - 0.01 * (follower_accel_mps2 * follower_accel_mps2)) - 10.0 * (1.0 if collision else 0.0)


def tables(cars: list) -> tuple[np.ndarray, np.ndarray]:
    """(ints (2, 16), floats (2, 10)) of `mjarl.sim.vehicle.CarAddress`es [follower, lead] (module docstring)."""
    ints = np.array([[car.qvel_x, car.qpos_x, *car.wheel_qvel, *car.actuators, *car.tyre_pairs,
                      UD_SPEED_START[car.name], UD_ACCEL_CMD[car.name]] for car in cars], dtype=np.int64)
    floats = np.array([[car.effective_mass_kg, car.wheel_radius_m, car.wheel_inertia_kgm2, *car.static_wheel_load_n,
                        car.load_transfer_n_per_mps2, car.chassis_x0_m, car.half_length_m] for car in cars],
                      dtype=np.float64)
    return ints, floats
