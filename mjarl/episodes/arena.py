"""Episodes on the batched core: one task in N worlds, the agent's car driven from outside, the other car
by its built-in driver, with per-world seeding, rewards, collision termination and time limits.

The gymnasium views (`mjarl.envs`) and the CLI run on this; the dm_control view (`mjarl.suite`) runs the
same functions of `mjarl.sim.core` on a single MjData.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mjarl.agents import batched, controllers, followers, leads
from mjarl.errors import ConfigError
from mjarl.sim.core import EpisodeStart, Observation, WorldBatch, check_accel, observe_outcome, step_settings
from mjarl.sim.pack import PhysicsPack
from mjarl.sim.rows import frozen_value
from mjarl.sim.spec import TaskSpec
from mjarl.sim.vehicle import ControllerConfig

EPISODE_STREAM, DRIVER_STREAM = 0, 1


def world_generators(seed: int | None, world: int) -> tuple[np.random.Generator, np.random.Generator]:
    """World `world`'s generators for episode draws and for its built-in driver.

    Derived from (seed, world) alone, so world i draws the same episodes whatever N is, and the
    dm_control view (world 0) matches world 0 of a batch.
    """
    entropy = np.random.SeedSequence(seed).entropy
    return tuple(np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy, spawn_key=(world, s))))
                 for s in (EPISODE_STREAM, DRIVER_STREAM))


def other_driver(spec: TaskSpec):
    """The built-in driver of the car the agent does not drive (a follower comes guarded)."""
    if spec.agent == "lead":
        kwargs = {"headway_s": spec.target_headway_s} if spec.follower in controllers.FOLLOWERS else {}
        driver = followers.load(spec.follower, **kwargs)
        driver.accel_range_mps2 = spec.follower_accel_mps2  # commands beyond it are counted as clipped
        return driver
    return leads.make_lead(spec.lead, control_timestep_s=spec.control_timestep_s,
                           speed_range_mps=spec.lead_speed_mps, accel_range_mps2=spec.lead_accel_mps2)


@dataclasses.dataclass(frozen=True)
class Step:
    """The outcome of one control step in every world."""

    obs: Observation
    reward: np.ndarray
    terminated: np.ndarray  # collision, or the built-in follower under test failed (NaN output)
    truncated: np.ndarray  # time limit without collision
    lead_cmd_mps2: np.ndarray  # commands after the task's limits, as applied
    follower_cmd_mps2: np.ndarray

    @classmethod
    def of(cls, obs: Observation, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
           lead_cmd_mps2: np.ndarray, follower_cmd_mps2: np.ndarray) -> Step:
        """`Step(...)` without the frozen dataclass's per-field `object.__setattr__` (a per-step cost, as
        `Observation.of_rows`); the object is the same."""
        return frozen_value(cls, {"obs": obs, "reward": reward, "terminated": terminated,
                                       "truncated": truncated, "lead_cmd_mps2": lead_cmd_mps2,
                                       "follower_cmd_mps2": follower_cmd_mps2})


def _split(streams: list[tuple[np.random.Generator, np.random.Generator]]) -> tuple[list, list]:
    """`world_generators` of every world -> (the episode generators, the driver generators)."""
    return [s[0] for s in streams], [s[1] for s in streams]


def _put_world_state(worlds: WorldBatch, row: int, state: np.ndarray, friction: float) -> Observation:
    """`Arena.set_world_state` on the worlds themselves; every world's observation after it."""
    if len(state) != worlds.batch.nstate:
        raise ConfigError(f"a state of {len(state)} values does not fit this model's {worlds.batch.nstate}")
    worlds.batch.state[row] = state
    for pair in (worlds.highway.follower.tyre_pairs, worlds.highway.lead.tyre_pairs):
        worlds.sim.pair_friction[row, pair, :2] = friction
    worlds.batch.forward(ids=np.array([row]))
    return worlds.observe()


def _check_seed(seed) -> None:
    if seed is not None and (not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0):
        raise ConfigError(f"seed must be a non-negative integer or None, got {seed!r}")


class Arena:
    """One task in N worlds on a `WorldBatch`.

    Pickling and `copy.deepcopy` rebuild the worlds (a `mujoco.batch.Batch` cannot be pickled) and load
    `state_dict()` into them, so a copy continues exactly as the original would; the built-in driver is
    rebuilt from the task and restored from its `state_dict` (a factory follower without one starts
    afresh), and `worlds.before_physics` is not carried over.
    """

    def __init__(self, spec: TaskSpec, num_worlds: int = 1, *, seed: int | None = None, nthread: int = 1,
                 controller: ControllerConfig = ControllerConfig(), worlds: WorldBatch | None = None) -> None:
        """`worlds`: run on these worlds (a member of a `PhysicsPack`, see `ArenaPack`) instead of new ones."""
        self.spec = spec
        self.worlds = worlds or WorldBatch(spec, num_worlds, nthread=nthread, controller=controller)
        self.num_worlds = self.worlds.num_worlds
        self.driver = other_driver(spec)
        self.episode_step = np.zeros(self.num_worlds, dtype=np.int64)
        self.start_speed_mps = np.zeros(self.num_worlds)  # of each world's current episode
        # what every step reads of the task and its driver, looked up once
        self._settings = step_settings([spec], [self.num_worlds])
        self._substeps = spec.substeps
        self.seed(seed)

    @property
    def driver(self):
        """The built-in driver of the car the agent does not drive (`other_driver`; may be replaced)."""
        return self._driver

    @driver.setter
    def driver(self, driver) -> None:
        self._driver = driver
        self._guarded = isinstance(driver, followers.GuardedFollower)  # read every step

    def seed(self, seed: int | None) -> None:
        """Reseed every world (takes effect at each world's next reset): world i from (seed, i)."""
        _check_seed(seed)
        self._episode_rngs, self._driver_rngs = _split([world_generators(seed, i) for i in range(self.num_worlds)])

    def seed_worlds(self, seeds) -> None:
        """Reseed world i as a one-world arena seeded `seeds[i]` is (from (seeds[i], 0)): gymnasium's
        convention for vector envs, where env i of `reset(seed=s)` is seeded s + i."""
        seeds = list(seeds)
        if len(seeds) != self.num_worlds:
            raise ConfigError(f"got {len(seeds)} seeds for {self.num_worlds} worlds")
        for seed in seeds:
            _check_seed(seed)
        self._episode_rngs, self._driver_rngs = _split([world_generators(seed, 0) for seed in seeds])

    def driver_rng_states(self, rows) -> list[dict]:
        """The built-in driver's generator states of worlds `rows` (see `restore_driver_rngs`)."""
        return [self._driver_rngs[int(i)].bit_generator.state for i in rows]

    def restore_driver_rngs(self, rows, states: list[dict]) -> None:
        """Put the built-in driver's generators of worlds `rows` back in `states`: a world stepped once
        past its episode's end (gymnasium's next-step autoreset) then restarts with the draws it would
        have had without that step."""
        for i, state in zip(rows, states, strict=True):
            self._driver_rngs[int(i)].bit_generator.state = state

    def reset(self, rows=None, start: EpisodeStart | None = None) -> Observation:
        """Start new episodes in the worlds `rows` (default: all); returns every world's observation.

        The episode start (friction, speed, gap) is drawn from each world's generator unless `start` gives
        it; the built-in driver is reset either way."""
        rows = np.arange(self.num_worlds) if rows is None else np.asarray(rows, dtype=np.int64).reshape(-1)
        if start is None:
            start = EpisodeStart.draw(self.spec, [self._episode_rngs[i] for i in rows])
        self.driver.reset(rows, [self._driver_rngs[i] for i in rows])
        self.episode_step[rows] = 0
        self.start_speed_mps[rows] = start.speed_mps
        self.obs = self.worlds.reset(rows, start)
        return self.obs

    def reset_ended(self, ended: np.ndarray) -> np.ndarray:
        """Start new episodes in the worlds whose episode `ended` (bool, (N,)); returns their rows."""
        rows = np.flatnonzero(ended)
        if len(rows):
            self.reset(rows)
        return rows

    def set_world_state(self, row: int, state: np.ndarray, friction: float) -> Observation:
        """Put world `row` in a recorded MuJoCo state (mjSTATE_INTEGRATION, as `Batch.state` rows hold it) on
        a road of `friction`, as a case replay does; returns every world's observation."""
        self.obs = _put_world_state(self.worlds, row, state, friction)
        return self.obs

    def state_dict(self) -> dict:
        """Everything that decides what the worlds do next: physics state, per-world friction and brakes,
        episode steps, the last observation, every generator and the built-in driver's state. Tensors,
        strings and numbers only, so that a checkpoint loads with `torch.load(weights_only=True)`."""
        import torch

        return {
            **_physics_state(self.worlds),
            "episode_step": torch.from_numpy(self.episode_step.copy()),
            "start_speed_mps": torch.from_numpy(self.start_speed_mps.copy()),
            "obs": {f.name: torch.from_numpy(np.asarray(getattr(self.obs, f.name)).copy())
                    for f in dataclasses.fields(self.obs)},
            "episode_rngs": _generator_states(self._episode_rngs),
            "driver_rngs": _generator_states(self._driver_rngs),
            **_driver_state(self.driver),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()` into an arena of the same task and world count."""
        _load_physics_state(self.worlds, state)
        self.episode_step[:] = state["episode_step"].numpy()
        if "start_speed_mps" in state:
            self.start_speed_mps[:] = state["start_speed_mps"].numpy()
        self.obs = Observation(**{k: v.numpy() for k, v in state["obs"].items()})
        _load_generator_states(self._episode_rngs, state["episode_rngs"])
        _load_generator_states(self._driver_rngs, state["driver_rngs"])
        _load_driver_state(self.driver, state)

    def __getstate__(self) -> dict:
        worlds = self.worlds
        started = hasattr(self, "obs")
        return {
            "spec": self.spec, "num_worlds": self.num_worlds, "nthread": worlds.batch.nthread,
            "controller": worlds.controller,
            "state": self.state_dict() if started else None,
            "episode_rngs": _generator_states(self._episode_rngs),
            "driver_rngs": _generator_states(self._driver_rngs),
        }

    def __setstate__(self, saved: dict) -> None:
        self.__init__(saved["spec"], saved["num_worlds"], nthread=saved["nthread"], controller=saved["controller"])
        if saved["state"] is not None:
            self.reset()  # gives the driver its rows and this arena's generators, then all is overwritten
            self.load_state_dict(saved["state"])
            self.worlds.batch.forward()  # derived quantities (positions for rendering); the state is unchanged
        _load_generator_states(self._episode_rngs, saved["episode_rngs"])
        _load_generator_states(self._driver_rngs, saved["driver_rngs"])

    def step(self, agent_accel_mps2, *, checked: bool = False) -> Step:
        """Advance every world one control step; the agent's car gets `agent_accel_mps2`, shape (N,)
        (`checked`: a float64 (N,) array the caller has validated as `check_accel` would)."""
        self.worlds.check_alone()  # before anything is applied or the driver advances
        self.worlds.apply_checked(*self.commands(agent_accel_mps2, checked=checked))
        self.worlds.batch.step(nstep=self._substeps)
        return self.end_step()

    def commands(self, agent_accel_mps2, reply: np.ndarray | None = None, *,
                 checked: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The (lead, follower) commands of a step, checked: the agent's (unless `checked` says the caller
        did), and the built-in driver's reply (`reply`, if the driver was asked already). An `ArenaPack`
        applies those of all its arenas, steps their physics and calls `end_step` on each."""
        if not checked:
            agent_accel_mps2 = checked_action(self, agent_accel_mps2)
        # after validation: a refused action must not advance the driver
        other = self.driver.act(self.obs) if reply is None else reply  # `batched.replies` of a pack of one
        if not self._guarded:  # a guard's reply is checked already
            other = check_accel(other, self.num_worlds, f"{'follower' if self.spec.agent == 'lead' else 'lead'} "
                                                        "acceleration")
        return (agent_accel_mps2, other) if self.spec.agent == "lead" else (other, agent_accel_mps2)

    def end_step(self) -> Step:
        """The outcome half of `step`, once the physics has stepped: the worlds' observation, and their
        rewards, flags and applied commands (one kernel call, `mjarl.sim.core.observe_outcome`)."""
        return self._ended(*observe_outcome(self.worlds.kernels.end_step, self.episode_step, self._settings,
                                            self._failed()))

    def _failed(self) -> np.ndarray:
        """The guard's failure flags of the follower under test (none where nothing guards it)."""
        return self.driver.failed if self._guarded else _NONE_FAILED

    def _ended(self, obs: Observation, flags: np.ndarray, outcome: np.ndarray) -> Step:
        """The step whose observation, flags and outcome `observe_outcome` gave (this arena's worlds)."""
        self.obs = obs
        return Step.of(obs, outcome[2], flags[1], flags[2], outcome[0], outcome[1])

    def failed_rows(self) -> np.ndarray:
        """The follower under test's failures, one per world (False where its guard has no row yet; none
        failed where nothing guards a follower)."""
        failed = self._failed()
        if len(failed) == self.num_worlds:
            return failed
        rows = np.zeros(self.num_worlds, dtype=bool)
        rows[:min(len(failed), self.num_worlds)] = failed[:self.num_worlds]
        return rows


_NONE_FAILED = np.zeros(0, dtype=bool)
"""The failures of a driver that records none (a scripted lead)."""


def checked_action(arena: Arena, agent_accel_mps2) -> np.ndarray:
    """The agent's command of a step, validated for `arena`'s worlds (`check_accel`)."""
    return check_accel(agent_accel_mps2, arena.num_worlds, f"{arena.spec.agent} acceleration")


# --- the pieces of `Arena.state_dict`: tensors, strings and numbers only ------------------------------


def _physics_state(worlds: WorldBatch) -> dict:
    """The worlds' MuJoCo state and their per-world friction and brakes."""
    import torch

    return {
        "physics": torch.from_numpy(worlds.batch.state.copy()),
        "pair_friction": torch.from_numpy(worlds.sim.pair_friction.copy()),
        "dof_frictionloss": torch.from_numpy(worlds.sim.dof_frictionloss.copy()),
    }


def _load_physics_state(worlds: WorldBatch, state: dict) -> None:
    """Restore `_physics_state` into worlds of the same shape."""
    if tuple(state["physics"].shape) != worlds.batch.state.shape:
        raise ConfigError(f"a saved state of shape {tuple(state['physics'].shape)} does not fit "
                         f"{worlds.batch.state.shape}")
    worlds.batch.state[:] = state["physics"].numpy()
    worlds.sim.pair_friction[:] = state["pair_friction"].numpy()
    worlds.sim.dof_frictionloss[:] = state["dof_frictionloss"].numpy()


def _generator_states(generators: list[np.random.Generator]) -> list[str]:
    """Each generator's state as JSON text."""
    import json

    return [json.dumps(g.bit_generator.state) for g in generators]


def _load_generator_states(generators: list[np.random.Generator], states: list[str]) -> None:
    """Put `_generator_states`' output back, one state per generator."""
    import json

    for g, s in zip(generators, states, strict=True):
        g.bit_generator.state = json.loads(s)


def _driver_state(driver: object) -> dict:
    """The built-in driver's own state (if it has a `state_dict`) and its guard's failure flags and clip
    counts."""
    import torch

    inner = getattr(driver, "inner", driver)
    return {
        "driver": {k: torch.from_numpy(np.asarray(v)) for k, v in inner.state_dict().items()}
        if hasattr(inner, "state_dict") else {},
        "driver_failed": torch.from_numpy(np.asarray(getattr(driver, "failed", np.zeros(0, bool))).copy()),
        "driver_clipped": torch.from_numpy(
            np.asarray(getattr(driver, "clipped", np.zeros(0, np.int64))).copy()
        ),
    }


def _load_driver_state(driver: object, state: dict) -> None:
    """Restore `_driver_state`'s entries of `state` (a checkpoint from before the guard's have none)."""
    inner = getattr(driver, "inner", driver)
    if state["driver"]:
        inner.load_state_dict({k: v.numpy() for k, v in state["driver"].items()})
    if "driver_failed" in state and isinstance(driver, followers.GuardedFollower):
        driver.failed = state["driver_failed"].numpy().copy()
    if "driver_clipped" in state and isinstance(driver, followers.GuardedFollower):
        driver.clipped = state["driver_clipped"].numpy().astype(np.int64)


class ArenaPack:
    """Several arenas (one per run: its own task, follower, seed and world count) on one `PhysicsPack`,
    stepped together: `step([action, ...])` is `[arena.step(action), ...]` with one physics call."""

    def __init__(self, specs: list[TaskSpec], worlds_each: list[int], seeds: list[int | None], *,
                 nthread: int = 1, controller: ControllerConfig = ControllerConfig()) -> None:
        if len(seeds) != len(specs):
            raise ConfigError(f"got {len(seeds)} seeds for {len(specs)} arenas")
        self.physics = PhysicsPack(specs, worlds_each, nthread=nthread, controller=controller)
        self.arenas = [Arena(spec, n, seed=seed, worlds=worlds)
                       for spec, n, seed, worlds in zip(specs, worlds_each, seeds, self.physics.members, strict=True)]
        bounds = self.physics.bounds
        self.spans = list(zip(self.arenas, bounds[:-1], bounds[1:], strict=True))
        """(arena, its first row, its row after the last) in the pack's rows."""
        # every arena's episode steps are rows of one array and its tasks' settings rows of one table, so
        # that one kernel call ends a step of all of them (`_end_all`)
        self._episode_step = np.zeros(bounds[-1], dtype=np.int64)
        for arena, start, stop in self.spans:
            arena.episode_step = self._episode_step[start:stop]
        self._settings = step_settings(specs, [a.num_worlds for a in self.arenas])
        self._joints: dict = {}  # the followers' joins, kept from step to step (`batched.replies`)

    def __len__(self) -> int:
        return len(self.arenas)

    @property
    def active(self) -> np.ndarray:
        """Which arenas step (see `PhysicsPack.active`); the others stand still."""
        return self.physics.active

    def step(self, actions: list) -> Steps:
        """One control step of every active arena, each with its agent's command (None for inactive ones)."""
        active = [i for i, on in enumerate(self.active) if on]
        # every action before any driver acts: a refused one must advance none
        checked = {i: checked_action(self.arenas[i], actions[i]) for i in active}
        replies = dict(zip(active, batched.replies([self.arenas[i].driver for i in active],
                                                   [self.arenas[i].obs for i in active], self._joints), strict=True))
        self.physics.apply([arena.commands(checked[i], replies[i], checked=True) if i in replies else None
                            for i, arena in enumerate(self.arenas)])
        self.physics.step()
        if self.active.all():
            return self._end_all()
        return Steps(arena.end_step() if on else None for arena, on in zip(self.arenas, self.active, strict=True))

    def _end_all(self) -> Steps:
        """Every arena's `end_step`, in one kernel call over the pack's rows (each world's numbers are those
        of its arena's own call), with their `joined` step."""
        failed = np.concatenate([arena.failed_rows() for arena in self.arenas])
        obs, flags, outcome = observe_outcome(self.physics.end_step, self._episode_step, self._settings, failed)
        steps = Steps(arena._ended(obs.worlds(start, stop), flags[:, start:stop], outcome[:, start:stop])
                      for arena, start, stop in self.spans)
        steps.joined = Step.of(obs, outcome[2], flags[1], flags[2], outcome[0], outcome[1])
        return steps


class Steps(list):
    """`ArenaPack.step`'s steps, one per arena (None for an arena that stood still), and `joined`: where
    every arena stepped, all their steps end to end, made by the same kernel call (the values of
    `rows.join_fields` of them, with no copy; their fields are views of its arrays), else None."""

    joined: Step | None = None


def joined_step(steps: list) -> Step | None:
    """The steps of every arena end to end where all stepped (`Steps.joined`; a lone arena's step is its
    own), else None."""
    if isinstance(steps, Steps):
        return steps.joined
    return steps[0] if len(steps) == 1 else None
