"""What every attack method shares: the interface an attack run drives (`Adversary`), the base of the
methods that choose an acceleration per control step (`SteppedAdversary`), the lockstep pack of such
methods (`Lockstep`), and the conversion of their state to what a `weights_only` checkpoint holds."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Protocol

import numpy as np
import torch

from mjarl.agents.strategies import Limits
from mjarl.episodes.arena import Arena, ArenaPack, Step, joined_step
from mjarl.errors import MjarlError
from mjarl.sim import rows
from mjarl.testing.methods.objective import COLLISION, Objective

OnStep = Callable[[Step, np.ndarray, "dict | None"], None]
OnReset = Callable[[np.ndarray], None]


class Adversary(Protocol):
    """What an attack run needs of a method."""

    name: str

    def collect(self, on_step: OnStep | None = None, on_reset: OnReset | None = None) -> dict:
        """Advance every world by a chunk of control steps, learning as it goes; see `mjarl.testing.methods`."""

    def state_dict(self) -> dict:
        """The whole state, as tensors, strings and numbers."""

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()`."""


class Pack(Protocol):
    """The adversaries of the runs of one pack, collecting together (`members[i]` drives arena i)."""

    members: list

    def collect(self, on_steps: list, on_resets: list) -> None:
        """One collect of every active arena of the pack; `on_steps[i]`/`on_resets[i]` are run i's
        callbacks (None for the inactive ones)."""


CHUNK_STEPS = 20
"""Control steps per `collect` of the stepped methods: the same 0.8 s as one A2C rollout, so that a
checkpoint every K collects means the same simulated time for every method."""


class AdversaryError(MjarlError):
    """An unknown attack method or a bad setting of one."""


def pack_state(value: object) -> object:
    """numpy arrays -> tensors, generators -> JSON strings, recursively (for weights_only checkpoints)."""
    if isinstance(value, np.ndarray):
        return torch.from_numpy(value.copy())
    if isinstance(value, np.random.Generator):
        return json.dumps(value.bit_generator.state)
    if isinstance(value, dict):
        return {k: pack_state(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [pack_state(v) for v in value]
    return value


def unpack_array(value: torch.Tensor) -> np.ndarray:
    return value.numpy().copy()


def set_rng(rng: np.random.Generator, state: str) -> None:
    rng.bit_generator.state = json.loads(state)


class SteppedAdversary:
    """Base of the methods that choose an acceleration per control step from the observation.

    Subclasses implement `act(view) -> (N,) m/s^2`, `episodes_started(rows)` and may override
    `observe(step, ended, view)` (after each step, before ended worlds restart) to learn. A subclass that
    names the per-world state `act` and `observe` work on in a `ROWS` of its own, and reads nothing else of
    itself there (the join is a copy of the first member), lets a pack's members run them once on their
    joined rows (`mjarl.sim.rows.join`; `Lockstep`); without one, each member acts and observes on its own."""

    name = "stepped"
    steps_per_collect = CHUNK_STEPS
    objective: Objective = COLLISION
    """What its scores read (`objective.Objective`): collision unless `aim` gave it requirements."""
    learns_from_objective = False
    """Whether its scores steer what it drives (then `aim` hands it the run's requirements)."""

    def __init__(self, arena: Arena, seed: int) -> None:
        spec = arena.spec
        if spec.agent != "lead":
            raise AdversaryError(f"an adversary drives the lead; task {spec.full_name} has agent={spec.agent!r}")
        self.arena = arena
        self.limits = Limits(spec.lead_speed_mps, spec.lead_accel_mps2, spec.control_timestep_s)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0xADE]))
        self._view = arena.reset().agent_vector()
        self.episodes_started(np.arange(arena.num_worlds))

    def use_objective(self, objective: Objective) -> None:
        """Score by `objective` from now on (before the first step: its state starts with the run)."""
        self.objective = objective

    def act(self, view: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def episodes_started(self, rows: np.ndarray) -> None:
        raise NotImplementedError

    def observe(self, step: Step, ended: np.ndarray, view: np.ndarray) -> None:
        """Learn from one control step (default: nothing); over the joined rows of several runs where
        `ROWS` says so."""

    def observing(self, step: Step) -> None:
        """Before `observe`, what each member reads on its own (its own objective, its own arena): default
        nothing. What `observe` needs of it then goes in a row of `ROWS`, so joined rows keep it."""

    def observed(self, ended: np.ndarray, view: np.ndarray) -> None:
        """After `observe`, what each member does on its own (draws from its own generator): default nothing."""

    def collect(self, on_step: OnStep | None = None, on_reset: OnReset | None = None) -> dict:
        """`CHUNK_STEPS` control steps in every world: the `Lockstep` of this adversary alone."""
        Lockstep([self]).collect([on_step], [on_reset])
        return {}

    def finish_step(self, step: Step, ended: np.ndarray, view: np.ndarray, on_step: OnStep | None,
                    on_reset: OnReset | None) -> None:
        """A control step past `observe`, each member on its own: `observed`, report the step, restart the
        ended worlds."""
        self.observed(ended, view)
        if on_step is not None:
            on_step(step, ended, None)
        if ended.any():
            rows = self.arena.reset_ended(ended)
            view = self.arena.obs.agent_vector()
            self.episodes_started(rows)
            if on_reset is not None:
                on_reset(rows)
        self._view = view

    def state_dict(self) -> dict:
        return pack_state({"rng": self.rng, "view": self._view, **self._extra_state()})

    def load_state_dict(self, state: dict) -> None:
        set_rng(self.rng, state["rng"])
        self._view = unpack_array(state["view"])
        self._load_extra_state(state)

    def _extra_state(self) -> dict:
        return {}

    def _load_extra_state(self, state: dict) -> None:
        pass


def aim(adversary: object, requirements: tuple) -> None:
    """Point a method that learns from its scores (`learns_from_objective`) at the run's requirements: it
    then minimises their robustness (`objective.Objective`; a requirement it cannot read moment by moment
    is refused here, in one line, before the run's folder is touched). Methods that do not learn from
    scores (`random`, `scripted`, the A2C learners with rewards of their own) drive as they do without
    requirements; the requirements judge what they find."""
    if not requirements or not getattr(adversary, "learns_from_objective", False):
        return
    arena = adversary.arena  # type: ignore[attr-defined]
    objective = Objective(requirements, arena.spec.control_timestep_s, f"`{adversary.name}`")  # type: ignore[attr-defined]
    if objective.searches:
        adversary.use_objective(objective)  # type: ignore[attr-defined]


class Lockstep:
    """Stepped adversaries, one per arena of `pack`, collecting together: `[a.collect(s, r) for ...]` with
    one physics call per control step (the pack of every method without one of its own). Members of a
    class with a `ROWS` of its own act and observe once on their joined rows (`mjarl.sim.rows.join`); the
    others, and a member alone, on their own: the same methods either way, so a pack writes the bytes of
    its runs alone."""

    def __init__(self, members: list[SteppedAdversary], pack: ArenaPack | None = None) -> None:
        """`pack`: the arenas of `members`, stepped as one; None: a single member on its own arena."""
        if pack is None and len(members) != 1:
            raise ValueError(f"a Lockstep without a pack steps one adversary, got {len(members)}")
        self.members, self.pack = members, pack
        self._joints: dict[tuple, rows.Joint] = {}

    def _active(self) -> np.ndarray:
        return np.ones(1, dtype=bool) if self.pack is None else self.pack.active.copy()

    def _step(self, actions: list) -> list[Step | None]:
        return [self.members[0].arena.step(actions[0])] if self.pack is None else self.pack.step(actions)

    def collect(self, on_steps: list, on_resets: list) -> None:
        """`CHUNK_STEPS` control steps of every active member's arena; `on_steps[i]`/`on_resets[i]` are
        member i's callbacks (None for the inactive ones)."""
        for _ in range(CHUNK_STEPS):
            active = self._active()
            steps = self._step(self._actions(active))
            live = [i for i, step in enumerate(steps) if step is not None]
            joined = joined_step(steps) if self.pack is not None else None  # every member's, end to end
            if joined is not None:  # each member's rows of the whole pack's arrays: the same values, one call
                ended_all, view_all = joined.terminated | joined.truncated, joined.obs.agent_vector()
                endeds = {i: ended_all[a:b] for i, (_, a, b) in enumerate(self.pack.spans)}
                views = {i: view_all[a:b] for i, (_, a, b) in enumerate(self.pack.spans)}
            else:
                endeds = {i: steps[i].terminated | steps[i].truncated for i in live}
                views = {i: steps[i].obs.agent_vector() for i in live}
            for i in live:
                self.members[i].observing(steps[i])
            for group in self._groups(live):
                counts = [len(views[i]) for i in group]
                if joined is not None and len(group) == len(self.members) > 1:  # all of them, in order
                    self._on_rows(group, counts, "observe", joined, ended_all, view_all)
                    continue
                self._on_rows(group, counts, "observe", rows.join_fields([steps[i] for i in group]),
                              rows.concat([endeds[i] for i in group]), rows.concat([views[i] for i in group]))
            for i in live:
                self.members[i].finish_step(steps[i], endeds[i], views[i], on_steps[i], on_resets[i])

    def _groups(self, live: list[int]) -> list[list[int]]:
        """Members `live` grouped: those of one class with a `ROWS` of its own together, each other alone."""
        groups: dict = {}
        for i in live:
            cls = type(self.members[i])
            groups.setdefault(cls if rows.joinable(cls) else i, []).append(i)
        return list(groups.values())

    def _on_rows(self, group: list[int], counts: list[int], method: str, *args: object) -> object:
        """Method `method` of the members `group` once on their joined rows, written back (`rows.join`
        kept from step to step as a `rows.Joint`, one per group)."""
        key = (tuple(group), tuple(counts))
        joint = self._joints.get(key)
        if joint is None:
            joint = self._joints[key] = rows.Joint([self.members[i] for i in group], counts)
        return joint.call(method, *args)

    def _actions(self, active: np.ndarray) -> list:
        """Each active member's `act`, on joined rows where it may."""
        actions: list = [None] * len(self.members)
        for group in self._groups([i for i, on in enumerate(active) if on]):
            views = [self.members[i]._view for i in group]
            counts = [len(v) for v in views]
            accel = self._on_rows(group, counts, "act", rows.concat(views))
            for i, part in zip(group, rows.split(np.asarray(accel), counts), strict=True):
                actions[i] = part
        return actions
