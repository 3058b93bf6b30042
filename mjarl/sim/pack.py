"""Several runs' worlds on the rows of one `mujoco.batch.Batch`, stepped by one call (`PhysicsPack`)."""

from __future__ import annotations

import numpy as np

from mjarl.errors import ConfigError
from mjarl.sim.core import (
    BatchRows,
    CommandLimits,
    SimArrays,
    WorldBatch,
    apply_actions,
    bound_end_step,
    check_world_count,
    new_batch,
)
from mjarl.sim.spec import TaskSpec
from mjarl.sim.vehicle import ControllerConfig, HighwayModel, load_highway


class PhysicsPack:
    """Several `WorldBatch`es (one per run, each with its own task and controller) on the rows of one
    `mujoco.batch.Batch`, stepped by one call: the per-call cost is paid once for all of them, and
    MuJoCo's threads see every world at once.

    The tasks must share the physics (timestep and control step); everything else (speed ranges,
    followers, episode lengths) may differ, since it acts through the commands each run applies."""

    def __init__(self, specs: list[TaskSpec], worlds_each: list[int], *, nthread: int = 1,
                 controller: ControllerConfig = ControllerConfig(), highway: HighwayModel | None = None) -> None:
        if not specs or len(specs) != len(worlds_each):
            raise ConfigError(f"a physics pack needs one world count per task, got {len(specs)} tasks and "
                              f"{len(worlds_each)} counts")
        physics = {(s.physics_timestep_s, s.control_timestep_s) for s in specs}
        if len(physics) > 1:
            raise ConfigError(f"the runs of a pack must share the physics and control timesteps, got {sorted(physics)}")
        counts = [check_world_count(n, "worlds") for n in worlds_each]
        total = check_world_count(sum(counts), "worlds of the pack")
        self.highway = highway or load_highway()
        self.spec = specs[0]
        self.batch = new_batch(self.highway, self.spec, total, nthread)
        bounds = np.concatenate([[0], np.cumsum(counts)])
        self.members = [
            WorldBatch(spec, n, controller=controller, highway=self.highway,
                       rows=BatchRows(self.batch, bounds[i], bounds[i + 1]))
            for i, (spec, n) in enumerate(zip(specs, counts, strict=True))
        ]
        self.active = np.ones(len(self.members), dtype=bool)
        """Members whose worlds step; one that has finished its run can be left standing."""
        self.controller = controller
        self.limits = CommandLimits.of_rows(specs, counts)
        self.sim = SimArrays.of_batch(self.batch)  # every row: the members' are views of these
        self.end_step = bound_end_step(self.highway, self.sim, self.spec.control_timestep_s)
        """`kernels.end_step` over every row (`mjarl.episodes.arena.ArenaPack` ends all its arenas' steps so)."""
        self.bounds = bounds.tolist()
        """Member i's rows are bounds[i]:bounds[i + 1]."""
        self._ids: tuple[bytes, np.ndarray | None] = (b"", None)

    def _active_ids(self) -> np.ndarray | None:
        """The Batch rows of the active members (None: all rows), recomputed only when `active` changes."""
        key = self.active.tobytes()
        if key != self._ids[0]:
            ids = np.concatenate([np.arange(m.batch.start, m.batch.stop)
                                  for m, on in zip(self.members, self.active, strict=True) if on])
            self._ids = (key, None if len(ids) == self.batch.nsim else ids)
        return self._ids[1]

    def apply(self, commands: list[tuple[np.ndarray, np.ndarray] | None]) -> None:
        """Apply every active member's checked (lead, follower) commands (`WorldBatch.check_commands`;
        None for the inactive): one call for all rows while every member is active, each its own else."""
        if self.limits is not None and self.active.all():
            given = [c for c in commands if c is not None]  # all of them, every member being active
            lead, follower = (np.concatenate([c[i] for c in given]) for i in (0, 1))
            apply_actions(self.highway, self.limits, self.controller, self.sim, lead, follower)
            for member in self.members:
                if member.before_physics is not None:
                    member.before_physics(member)
            return
        for member, command in zip(self.members, commands, strict=True):
            if command is not None:
                member.apply_checked(*command)

    def step(self) -> None:
        """One control step of every active member, whose commands `apply` (or each member's
        `WorldBatch.apply`) has set; each member then observes its worlds (`WorldBatch.observe`, or an
        arena's `end_step`)."""
        self.batch.step(ids=self._active_ids(), nstep=self.spec.substeps)
