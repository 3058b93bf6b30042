"""The batched world core: N independent highway worlds stepped together in one `mujoco.batch.Batch`.

The functions at the top of this module are the single implementation of the observation, the lead's
speed limits, the controller hook-up, the reward and the episode start. They take arrays with a leading
world axis (`SimArrays`), so `WorldBatch` (N worlds) and the dm_control `Physics` (one `MjData`, N = 1)
share them.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import mujoco
import mujoco.batch
import numpy as np
from numpy.typing import ArrayLike

from mjarl.errors import ConfigError, MjarlError
from mjarl.sim import kernels
from mjarl.sim.kernels import (  # defined there: the kernels compile them in
    HEADWAY_MAX_S,
    HEADWAY_SPEED_FLOOR_MPS,
    INVERSE_HEADWAY_CAP,  # noqa: F401  (the reward's cap, re-exported)
    UD_ACCEL_CMD,
    UD_SPEED_START,
)
from mjarl.sim.rows import frozen_value
from mjarl.sim.spec import REWARDS, TaskSpec
from mjarl.sim.vehicle import ControllerConfig, HighwayModel, load_highway


class ActionError(MjarlError):
    """An acceleration command of the wrong shape, or not finite; the physics state is left untouched."""


@dataclasses.dataclass
class SimArrays:
    """Views of the simulation fields the core reads and writes, each (N, ...), live."""

    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    userdata: np.ndarray
    sensordata: np.ndarray  # read-only in a Batch: refreshed by every step/forward
    dof_frictionloss: np.ndarray  # per-world brake state
    pair_friction: np.ndarray  # (N, npair, 5): per-world road friction

    @classmethod
    def of_batch(cls, batch: mujoco.batch.Batch | BatchRows) -> SimArrays:
        """Live views of every world of a Batch (or of a pack's rows of one)."""
        return cls(qpos=batch.bind("qpos"), qvel=batch.bind("qvel"), ctrl=batch.bind("ctrl"),
                   userdata=batch.bind("userdata"), sensordata=batch.bind("sensordata"),
                   dof_frictionloss=batch.expand("dof_frictionloss"), pair_friction=batch.expand("pair_friction"))

    @classmethod
    def of_mjdata(cls, model: mujoco.MjModel, data: mujoco.MjData) -> SimArrays:
        """A single world as N = 1 (views into the model and data, no copies)."""
        return cls(
            qpos=data.qpos[None],
            qvel=data.qvel[None],
            ctrl=data.ctrl[None],
            userdata=data.userdata[None],
            sensordata=data.sensordata[None],
            dof_frictionloss=model.dof_frictionloss[None],
            pair_friction=model.pair_friction[None],
        )


@dataclasses.dataclass(frozen=True)
class Observation:
    """What both cars' drivers may see, one entry per world. SI units."""

    follower_speed_mps: np.ndarray
    follower_accel_mps2: np.ndarray  # achieved, mean over the last control step
    relative_speed_mps: np.ndarray  # lead minus follower: negative while closing in
    gap_m: np.ndarray  # bumper to bumper; <= 0 once the cars touch
    headway_s: np.ndarray  # t_h = gap / v_f, see HEADWAY_SPEED_FLOOR_MPS and HEADWAY_MAX_S
    lead_speed_mps: np.ndarray
    lead_accel_mps2: np.ndarray  # achieved, mean over the last control step
    friction: np.ndarray  # road friction of the episode
    collision: np.ndarray  # bool: the chassis-chassis contact sensor fired

    @classmethod
    def of_rows(cls, values: np.ndarray, collision: np.ndarray) -> Observation:
        """The observation whose fields are the rows of `values` (`mjarl.sim.kernels.OBS_ROWS`' order) and
        `collision`: views, no copies. Made without the generated `__init__` (whose per-field
        `object.__setattr__` of a frozen dataclass cost 3 us a control step), and each float field's view is
        made on its first read (`_RowField`): eight views cost 3.5 us a step, and a gym env or a pack's
        joined rows read none of them. The object is the same: every field reads as it did."""
        # `_rows` is not a field: `agent_vector`, `floats_of` and the lazy fields read the rows at once
        return frozen_value(cls, {"collision": collision, "_rows": values})

    @classmethod
    def join_values(cls, items: list[Observation]) -> Observation | None:
        """`rows.join_fields` of observations made by `of_rows`: their rows end to end in two calls (None
        where one was made otherwise: joined field by field)."""
        if not all("_rows" in item.__dict__ for item in items):
            return None
        return cls.of_rows(np.concatenate([item.__dict__["_rows"] for item in items], axis=1),
                           np.concatenate([item.collision for item in items]))

    def worlds(self, start: int, stop: int) -> Observation:
        """Worlds start:stop of an observation made by `of_rows`, as one made so (views, no copies)."""
        return Observation.of_rows(self.__dict__["_rows"][:, start:stop], self.collision[start:stop])

    def agent_vector(self) -> np.ndarray:
        """(N, 4) float32 [v_f, a_f, v_rel, t_h]: the adversary's (and RL follower's) observation."""
        rows = self.__dict__.get("_rows")
        if rows is not None:  # made by `of_rows`: the fields are these rows, the agent's four first
            return rows[:4].T.astype(np.float32, order="C")
        out = np.empty((len(self.headway_s), 4), dtype=np.float32)
        out[:, 0] = self.follower_speed_mps
        out[:, 1] = self.follower_accel_mps2
        out[:, 2] = self.relative_speed_mps
        out[:, 3] = self.headway_s
        return out

    def floats_of(self, i: int) -> list[float]:
        """World i's float fields as Python floats, in `mjarl.sim.kernels.OBS_ROWS`' order (the agent's
        [v_f, a_f, v_rel, t_h] first): one call where the fields are one buffer's rows (`of_rows`)."""
        rows = self.__dict__.get("_rows")
        if rows is not None:
            return rows[:, i].tolist()
        return [getattr(self, name)[i].item() for name in kernels.OBS_ROWS]

    def row(self, i: int) -> dict[str, float | bool]:
        """World i as a dict of Python scalars (for summaries and logs)."""
        return {f.name: getattr(self, f.name)[i].item() for f in dataclasses.fields(self)}


class _RowField:
    """An `Observation` float field, where `of_rows` made the observation: its row of the values, made on
    the first read and kept. A non-data descriptor: the instance's own value (which the generated
    `__init__` sets, as it sets every field) comes first, so only observations made by `of_rows` reach it."""

    __slots__ = ("index", "name")

    def __init__(self, name: str, index: int) -> None:
        self.name, self.index = name, index

    def __get__(self, obs: Observation | None, owner: type | None = None) -> Any:
        if obs is None:  # looked up on the class
            return self
        view = obs.__dict__[self.name] = obs.__dict__["_rows"][self.index]
        return view


for _index, _name in enumerate(kernels.OBS_ROWS):  # after @dataclass, which took the fields without defaults
    setattr(Observation, _name, _RowField(_name, _index))


def headway(gap_m: np.ndarray, follower_speed_mps: np.ndarray) -> np.ndarray:
    """Time headway t_h = x_rel / v_f in s, finite everywhere (0 once the gap closes)."""
    speed = np.maximum(follower_speed_mps, HEADWAY_SPEED_FLOOR_MPS)
    return np.minimum(np.maximum(gap_m, 0.0) / speed, HEADWAY_MAX_S)


@dataclasses.dataclass(frozen=True)
class BoundKernels:
    """The per-step kernels of given worlds with their fixed arguments bound (the worlds' live arrays, the
    cars' tables, the limits and controller): a step passes only what changes, which is most of what a
    step of one gym env costs besides the physics (issue 32)."""

    apply: Callable[[np.ndarray, np.ndarray], None]
    """(lead, follower) float64 (N,) commands -> `kernels.apply_commands`."""
    end_step: Callable[..., None]
    """`kernels.end_step` from its episode step on."""


def bound_kernels(hm: HighwayModel, limits: CommandLimits, controller: ControllerConfig, sim: SimArrays,
                  control_timestep_s: float) -> BoundKernels:
    """`BoundKernels` of the worlds `sim` (their arrays are live views, fixed for the worlds' lifetime)."""
    return BoundKernels(apply=_bound_apply(hm, limits, controller, sim),
                        end_step=bound_end_step(hm, sim, control_timestep_s))


def bound_end_step(hm: HighwayModel, sim: SimArrays, control_timestep_s: float) -> Callable[..., None]:
    """`kernels.end_step` of the worlds `sim`, from its episode step on (`BoundKernels.end_step`; a
    `PhysicsPack`'s, over all its rows)."""
    cars_i, cars_f = hm.kernel_tables
    return functools.partial(kernels.end_step, sim.qpos, sim.qvel, sim.userdata, sim.sensordata,
                             sim.pair_friction, cars_i, cars_f, hm.rear_end_sensor, control_timestep_s)


def observe_outcome(end_step: Callable[..., None], episode_step: np.ndarray,
                    settings: tuple[np.ndarray, np.ndarray],
                    failed: np.ndarray) -> tuple[Observation, np.ndarray, np.ndarray]:
    """`observe`, and the step's outcome in the same kernel call (`end_step`: the worlds' bound
    `kernels.end_step`, which advances `episode_step`; `settings`: the worlds' `step_settings`):
    (observation, flags (3, N) [collision, terminated, truncated], outcome (3, N) [lead command, follower
    command, reward])."""
    n = episode_step.shape[0]
    rows, flags = np.empty((len(kernels.OBS_ROWS) + 3, n)), np.empty((3, n), dtype=bool)
    end_step(episode_step, *settings, failed, rows, flags)
    return Observation.of_rows(rows[:len(kernels.OBS_ROWS)], flags[0]), flags, rows[len(kernels.OBS_ROWS):]


def step_settings(specs: list[TaskSpec], counts: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """What `kernels.end_step` reads of the tasks of worlds end to end (`counts[i]` worlds of `specs[i]`):
    (2, N) int64 [episode steps, reward kind] and (N,) the reward's target headway, s."""
    ints = np.concatenate([np.array([[s.episode_steps], [reward_kind(s)]], dtype=np.int64).repeat(n, axis=1)
                           for s, n in zip(specs, counts, strict=True)], axis=1)
    targets = np.concatenate([np.full(n, float(s.target_headway_s)) for s, n in zip(specs, counts, strict=True)])
    return ints, targets


def observe(hm: HighwayModel, sim: SimArrays, control_timestep_s: float) -> Observation:
    """Observation of every world from its simulation state (one kernel call, `mjarl.sim.kernels.observe`;
    the fields are rows of one new buffer, so an observation never changes after it is made)."""
    n = sim.qpos.shape[0]
    out = np.empty((len(kernels.OBS_ROWS), n))
    collision = np.empty(n, dtype=bool)
    cars_i, cars_f = hm.kernel_tables
    kernels.observe(sim.qpos, sim.qvel, sim.userdata, sim.sensordata, sim.pair_friction, cars_i, cars_f,
                    hm.rear_end_sensor, control_timestep_s, out, collision)
    return Observation.of_rows(out, collision)


def check_accel(value: ArrayLike, num_worlds: int, name: str) -> np.ndarray:
    """Validate an acceleration command for N worlds: shape (N,) or (N, 1), all finite. Returns (N,)."""
    accel = np.asarray(value, dtype=np.float64)
    if accel.shape != (num_worlds,):
        if accel.shape != (num_worlds, 1) and not (num_worlds == 1 and accel.size == 1):
            raise ActionError(f"{name} must have shape ({num_worlds},) or ({num_worlds}, 1), got {accel.shape}")
        accel = accel.reshape(num_worlds)
    if not np.isfinite(accel).all():
        bad = np.flatnonzero(~np.isfinite(accel))
        raise ActionError(
            f"{name} must be finite, got {accel[bad].tolist()} in worlds {bad.tolist()}; "
            "the physics state was left untouched"
        )
    return accel


@dataclasses.dataclass(frozen=True)
class CommandLimits:
    """What the core clips the commands to, as (low, high) pairs of numbers (one task) or of (N,) arrays
    (the tasks of a `PhysicsPack`'s rows): elementwise the same operations, so the same bytes either way."""

    lead_accel_mps2: tuple
    lead_speed_mps: tuple
    follower_accel_mps2: tuple
    control_timestep_s: float
    abs_brakes: bool

    @classmethod
    def of(cls, spec: TaskSpec) -> CommandLimits:
        """The limits of one task (made once per task: `_limits_of`)."""
        return _limits_of(spec)

    @functools.cached_property
    def per_world(self) -> bool:
        """Whether the limits are arrays of one per row (a pack's), not numbers (numpy's `clip` resolved a
        tie of signed zeros by that, and the kernels keep its bytes)."""
        return isinstance(self.lead_accel_mps2[0], np.ndarray)

    @functools.cached_property
    def table(self) -> np.ndarray:
        """(1 or N, 6) rows [lead a_min, a_max, v_min, v_max, follower a_min, a_max], as the kernels read them."""
        columns = [*self.lead_accel_mps2, *self.lead_speed_mps, *self.follower_accel_mps2]
        return np.ascontiguousarray(np.broadcast_arrays(*[np.asarray(c, dtype=np.float64) for c in columns]),
                                    dtype=np.float64).reshape(6, -1).T.copy()

    @classmethod
    def of_rows(cls, specs: list[TaskSpec], counts: list[int]) -> CommandLimits | None:
        """Per-row limits of consecutive blocks of `counts` worlds, one task each; None if the tasks
        differ in brakes or control step (then each applies its own)."""
        if len({(s.brakes, s.control_timestep_s) for s in specs}) > 1:
            return None

        def rows(pair: str) -> tuple[np.ndarray, np.ndarray]:
            low, high = (np.repeat([getattr(s, pair)[i] for s in specs], counts).astype(float) for i in (0, 1))
            return low, high

        return cls(rows("lead_accel_mps2"), rows("lead_speed_mps"), rows("follower_accel_mps2"),
                   specs[0].control_timestep_s, specs[0].brakes == "abs")


@functools.lru_cache(maxsize=64)
def _limits_of(spec: TaskSpec) -> CommandLimits:
    return CommandLimits(spec.lead_accel_mps2, spec.lead_speed_mps, spec.follower_accel_mps2,
                         spec.control_timestep_s, spec.brakes == "abs")


def limit_lead_accel(spec: TaskSpec | CommandLimits, accel_mps2: np.ndarray, lead_speed_mps: np.ndarray) -> np.ndarray:
    """The lead's plausibility limits: acceleration within the task's range, and no more than keeps the
    speed inside the task's speed range by the end of the control step (never a teleport):
    clip(a, clip((v_min - v) / dt, a_min, a_max), clip((v_max - v) / dt, a_min, a_max))."""
    limits = spec if isinstance(spec, CommandLimits) else CommandLimits.of(spec)
    accel = np.asarray(accel_mps2, dtype=np.float64)
    out = np.empty(len(accel))
    kernels.lead_limits(accel, np.asarray(lead_speed_mps, dtype=np.float64), limits.table, limits.per_world,
                        limits.control_timestep_s, out)
    return out


def apply_actions(
    hm: HighwayModel,
    spec: TaskSpec | CommandLimits,
    controller: ControllerConfig,
    sim: SimArrays,
    lead_accel_mps2: np.ndarray,
    follower_accel_mps2: np.ndarray,
) -> None:
    """Limit both commands, remember them and the speeds at the step start, and set the wheel actions
    (with the task's brakes: locking, or anti-lock limited by each world's road friction): one call of
    `mjarl.sim.kernels.apply_commands` for every world."""
    limits = spec if isinstance(spec, CommandLimits) else CommandLimits.of(spec)
    _bound_apply(hm, limits, controller, sim)(np.asarray(lead_accel_mps2, dtype=np.float64),
                                              np.asarray(follower_accel_mps2, dtype=np.float64))


def _bound_apply(hm: HighwayModel, limits: CommandLimits, controller: ControllerConfig,
                 sim: SimArrays) -> Callable[[np.ndarray, np.ndarray], None]:
    """`kernels.apply_commands` with every argument but the two commands bound."""
    cars_i, cars_f = hm.kernel_tables
    return functools.partial(kernels.apply_commands, sim.qvel, sim.ctrl, sim.userdata, sim.dof_frictionloss,
                             sim.pair_friction, limits.table, limits.per_world, limits.control_timestep_s,
                             cars_i, cars_f, controller.kernel_params, limits.abs_brakes)


def reward(spec: TaskSpec, obs: Observation) -> np.ndarray:
    """Per-world reward for the task's agent (one kernel call, `mjarl.sim.kernels.rewards`; an arena's step
    computes it in `kernels.end_step`, the same function).

    inverse_headway (the adversary, from the paper): min(1 / t_h, 100).
    headway_tracking (a follower): exp(-((t_h - target) / 0.5)^2) - 0.01 a_f^2, and -10 on collision:
    favours the target headway, penalises harsh control and collisions.
    """
    headway_s = np.ascontiguousarray(obs.headway_s, np.float64)
    out = np.empty(len(headway_s))
    kernels.rewards(reward_kind(spec), headway_s, np.ascontiguousarray(obs.follower_accel_mps2, np.float64),
                    np.ascontiguousarray(obs.collision, np.bool_), float(spec.target_headway_s), out)
    return out


def reward_kind(spec: TaskSpec) -> int:
    """The task's reward as the kernels take it: its index in `REWARDS` (`kernels.INVERSE_HEADWAY`, ...)."""
    return REWARDS.index(spec.reward)


@dataclasses.dataclass(frozen=True)
class EpisodeStart:
    """What a new episode draws, per world: road friction, common start speed, initial bumper gap."""

    friction: np.ndarray
    speed_mps: np.ndarray
    gap_m: np.ndarray

    @classmethod
    def draw(cls, spec: TaskSpec, rngs: list[np.random.Generator]) -> EpisodeStart:
        """One draw per generator (one generator per world, so worlds stay independent of N)."""
        v_lo, v_hi = spec.start_speed_mps
        h, spread = spec.initial_headway_s, spec.initial_headway_spread_s
        friction, speed, headway = [], [], []
        for rng in rngs:
            friction.append(spec.friction_values[rng.integers(len(spec.friction_values))])
            speed.append(rng.uniform(v_lo, v_hi))
            headway.append(rng.uniform(h - spread, h + spread) if spread > 0 else h)
        speed_mps = np.array(speed)
        return cls(friction=np.array(friction), speed_mps=speed_mps, gap_m=np.array(headway) * speed_mps)

    def __post_init__(self) -> None:
        bad = ~((self.friction > 0) & (self.friction <= 2))
        if np.any(bad):
            raise ConfigError(f"road friction must be in (0, 2], got {self.friction[bad].tolist()}")
        if np.any(self.speed_mps < 0) or np.any(self.gap_m <= 0):
            raise ConfigError(
                f"start speeds must be >= 0 m/s and gaps > 0 m, got {self.speed_mps.tolist()} and {self.gap_m.tolist()}"
            )


def write_start(hm: HighwayModel, sim: SimArrays, rows: np.ndarray, start: EpisodeStart) -> None:
    """Place both cars at rest height, rolling without slip at the start speed, `gap_m` apart, on a road
    of the given friction; brakes released. `rows` selects the worlds (state already reset)."""
    fol, lead = hm.follower, hm.lead
    for car in (fol, lead):
        sim.qpos[rows, car.qpos_z] = hm.rest_z_m
        sim.qpos[rows, car.qpos_pitch] = hm.rest_pitch_rad
        sim.qvel[rows, car.qvel_x] = start.speed_mps
        sim.qvel[np.ix_(rows, car.wheel_qvel)] = (start.speed_mps / car.wheel_radius_m)[:, None]
        sim.dof_frictionloss[np.ix_(rows, car.wheel_qvel)] = 0.0
        sim.ctrl[np.ix_(rows, car.actuators)] = 0.0
        sim.pair_friction[np.ix_(rows, car.tyre_pairs, np.array([0, 1]))] = start.friction[:, None, None]
    sim.qpos[rows, fol.qpos_x] = 0.0
    lead_x = fol.chassis_x0_m + fol.half_length_m + start.gap_m + lead.half_length_m
    sim.qpos[rows, lead.qpos_x] = lead_x - lead.chassis_x0_m
    sim.userdata[rows, UD_SPEED_START["follower"]] = start.speed_mps
    sim.userdata[rows, UD_SPEED_START["lead"]] = start.speed_mps
    sim.userdata[rows, UD_ACCEL_CMD["follower"]] = 0.0
    sim.userdata[rows, UD_ACCEL_CMD["lead"]] = 0.0


MAX_WORLDS = 4096
"""Worlds in one batch at most. Each world's MjData reserves about 2.2 MB (mostly its arena), so 4096
worlds ask for about 9 GB; more is a typo, and would end in `std::bad_alloc` or the OOM killer."""


def check_world_count(value: object, name: str = "num_worlds") -> int:
    """`value` as a world count in [1, MAX_WORLDS], or a ConfigError naming it (bools and 2.7 refused)."""
    if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)) or not 1 <= value <= MAX_WORLDS:
        raise ConfigError(f"{name} must be a positive integer, got {value!r} (at most {MAX_WORLDS})")
    return int(value)


class PackError(MjarlError):
    """Packed worlds used as if they were alone (stepped by themselves)."""


PACKED_STEP = "the worlds of a physics pack step together: call PhysicsPack.step"


class BatchRows:
    """Rows [start, stop) of a `mujoco.batch.Batch` shared by a `PhysicsPack`, with the part of the Batch
    interface a `WorldBatch` uses: live views of the rows' state, fields and warnings, and reset and
    forward of row ids counted from `start`. Its physics steps with the pack (`PhysicsPack.step`), never
    alone. Each world of a Batch steps from its own state and model fields only, so a world's physics is
    the same bit for bit in a Batch of 16 or of 256 (tests/test_packing.py)."""

    def __init__(self, parent: mujoco.batch.Batch, start: int, stop: int) -> None:
        self.parent, self.start, self.stop = parent, int(start), int(stop)
        self.rows = slice(self.start, self.stop)
        self.state = parent.state[self.rows]
        self.warning = parent.warning[self.rows]

    @property
    def nsim(self) -> int:
        return self.stop - self.start

    @property
    def nstate(self) -> int:
        return self.parent.nstate

    @property
    def nthread(self) -> int:
        return self.parent.nthread

    @property
    def model(self) -> mujoco.MjModel:
        return self.parent.model

    def _ids(self, ids: ArrayLike | None) -> np.ndarray:
        local = np.arange(self.nsim) if ids is None else np.asarray(ids, dtype=np.int64).reshape(-1)
        return local + self.start

    def bind(self, name: str) -> np.ndarray:
        return self.parent.bind(name)[self.rows]

    def expand(self, name: str) -> np.ndarray:
        return self.parent.expand(name)[self.rows]

    def reset(self, ids: ArrayLike | None = None, stage: int = mujoco.mjtStage.mjSTAGE_ACC) -> None:
        self.parent.reset(ids=self._ids(ids), stage=stage)

    def forward(self, ids: ArrayLike | None = None) -> None:
        self.parent.forward(ids=self._ids(ids))

    def step(self, ids: ArrayLike | None = None, nstep: int = 1) -> None:
        raise PackError(PACKED_STEP)

    def get_data(self, sim: int, data: mujoco.MjData | None = None) -> mujoco.MjData:
        return self.parent.get_data(self.start + int(sim), data)

    def get_model(self, sim: int, model: mujoco.MjModel | None = None) -> mujoco.MjModel:
        return self.parent.get_model(self.start + int(sim), model)


class WorldBatch:
    """N highway worlds in one `mujoco.batch.Batch`, each with its own friction, state and brakes.

    Physics only: drivers, rewards and episode bookkeeping live in `mjarl.episodes.arena.Arena`.
    """

    def __init__(
        self,
        spec: TaskSpec,
        num_worlds: int,
        *,
        nthread: int = 1,
        controller: ControllerConfig = ControllerConfig(),
        highway: HighwayModel | None = None,
        rows: BatchRows | None = None,
    ) -> None:
        """`rows`: run on these rows of a `PhysicsPack`'s Batch instead of a Batch of its own (then
        `num_worlds` must match and physics steps with the pack)."""
        check_world_count(num_worlds)
        self.spec = spec
        self.limits = CommandLimits.of(spec)
        self.controller = controller
        self.highway = highway or load_highway()
        self.num_worlds = int(num_worlds)
        if rows is not None:
            if rows.nsim != self.num_worlds:
                raise ConfigError(f"{rows.nsim} pack rows given for {self.num_worlds} worlds")
            self.batch: mujoco.batch.Batch | BatchRows = rows
        else:
            self.batch = new_batch(self.highway, spec, self.num_worlds, nthread)
        self.before_physics: Callable[[WorldBatch], None] | None = None
        """Called with the worlds just before every physics step of `step` (benchmarks record with it)."""
        self.sim = SimArrays.of_batch(self.batch)
        self.kernels = bound_kernels(self.highway, self.limits, controller, self.sim, spec.control_timestep_s)

    def reset(self, rows: ArrayLike, start: EpisodeStart) -> Observation:
        """Start new episodes in the worlds `rows` (indices); other worlds are untouched."""
        rows = np.asarray(rows, dtype=np.int64).reshape(-1)
        if len(start.friction) != len(rows):
            raise ConfigError(f"got {len(start.friction)} episode starts for {len(rows)} worlds")
        self.batch.reset(ids=rows, stage=mujoco.mjtStage.mjSTAGE_NONE)
        write_start(self.highway, self.sim, rows, start)
        self.batch.forward(ids=rows)
        return self.observe()

    def check_alone(self) -> None:
        """Refuse (`PackError`) to step worlds that are rows of a `PhysicsPack`: the pack steps them."""
        if isinstance(self.batch, BatchRows):
            raise PackError(PACKED_STEP)

    def step(self, lead_accel_mps2: ArrayLike, follower_accel_mps2: ArrayLike) -> Observation:
        """One control step in every world: validate, limit and apply both commands, then substep."""
        self.check_alone()  # before anything is applied
        self.apply(lead_accel_mps2, follower_accel_mps2)
        self.batch.step(nstep=self.spec.substeps)
        return self.observe()

    def apply(self, lead_accel_mps2: ArrayLike, follower_accel_mps2: ArrayLike) -> None:
        """The first half of `step`: validate, limit and apply both commands (a pack then steps)."""
        self.apply_checked(*self.check_commands(lead_accel_mps2, follower_accel_mps2))

    def check_commands(self, lead_accel_mps2: ArrayLike, follower_accel_mps2: ArrayLike) -> tuple:
        """Both commands validated (`check_accel`), as (N,) arrays; nothing is applied."""
        return (check_accel(lead_accel_mps2, self.num_worlds, "lead acceleration"),
                check_accel(follower_accel_mps2, self.num_worlds, "follower acceleration"))

    def apply_checked(self, lead: np.ndarray, follower: np.ndarray) -> None:
        """`apply` of commands `check_commands` gave (float64 (N,) arrays)."""
        self.kernels.apply(lead, follower)
        if self.before_physics is not None:
            self.before_physics(self)

    def observe(self) -> Observation:
        """Observation of every world at its current state."""
        return observe(self.highway, self.sim, self.spec.control_timestep_s)

    def warning_counts(self) -> np.ndarray:
        """MuJoCo warnings (instability, contact buffer, ...) raised in each world since its reset, (N,)."""
        return self.batch.warning[:, :, 1].sum(axis=1)


def new_batch(highway: HighwayModel, spec: TaskSpec, num_worlds: int, nthread: int = 1) -> mujoco.batch.Batch:
    """A Batch of `num_worlds` highway worlds at the task's physics timestep."""
    model = copy.copy(highway.model)
    model.opt.timestep = spec.physics_timestep_s
    try:
        return mujoco.batch.Batch(model, num_worlds, nthread=nthread)
    except (MemoryError, RuntimeError) as exc:  # std::bad_alloc arrives as MemoryError
        raise ConfigError(
            f"cannot allocate {num_worlds} worlds ({type(exc).__name__}: {exc}); use fewer worlds"
        ) from None
