"""Attack runs packed into one Batch: several runs (any seeds, ranges and followers) step in lockstep on
the rows of one `mujoco.batch.Batch` (`ArenaPack`). A method with a pack of its own (`Method.pack`:
`paper`'s stacked learners) packs only with runs of itself and the same settings; every other method's
adversaries step alone in lockstep (`methods.Lockstep`), any of them in one pack.

Each run keeps its own folder, rows, cases and checkpoint, in the format of a run alone: a packed run's
folder resumes packed or alone, and `mjarl report` and `mjarl replay` see no difference. A run packed
computes the same bytes as alone (tests/test_packing.py), and alone and packed runs share one loop
(`attack.run_until_done`).

    pack = AttackPack([(config_a, folder_a), (config_b, folder_b), ...])
    pack.run()
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from mjarl.episodes.arena import ArenaPack
from mjarl.errors import ConfigError
from mjarl.testing import methods
from mjarl.testing.attack import AttackConfig, AttackRun, RunEngine, run_until_done

MAX_PACK = 16
"""Runs per pack at most: 16 runs of 16 worlds fill a Batch of 256, where the closed loop already runs at
about 0.9 of the physics rate (docs/performance.md); bigger packs gain little and cost memory."""


LOCKSTEP = "lockstep"
"""The pack kind of every method without a pack of its own."""


def pack_kind(config: AttackConfig) -> str:
    """Runs of one kind can share a pack: a method's own pack (`Method.pack`), or `LOCKSTEP`."""
    method = methods.get(config.adversary)
    return method.name if method.pack is not None else LOCKSTEP


def _pack_key(config: AttackConfig) -> tuple:
    """Runs with the same key can share a pack: a method's own pack needs the same worlds and settings."""
    kind = pack_kind(config)
    return (kind, config.worlds, None if kind == LOCKSTEP else config.method_settings())


def check_packable(configs: list[AttackConfig]) -> None:
    """The runs of one pack: one kind (and for a method's own pack, one world count and settings), at most
    MAX_PACK."""
    if not configs:
        raise ConfigError("a pack needs at least one run")
    if len(configs) > MAX_PACK:
        raise ConfigError(f"a pack holds at most {MAX_PACK} runs, got {len(configs)}")
    kinds = {pack_kind(c) for c in configs}
    if len(kinds) > 1:
        own = sorted(kinds - {LOCKSTEP})
        raise ConfigError(f"runs of {', '.join(f'`{k}`' for k in own)} pack only with runs of the same method, "
                          f"got methods {sorted({c.adversary for c in configs})}")
    if kinds != {LOCKSTEP} and len({_pack_key(c) for c in configs}) > 1:
        raise ConfigError(f"packed `{kinds.pop()}` runs need the same worlds and method settings (actor_lr too)")


def plan(configs: list[AttackConfig], jobs: int, max_pack: int = MAX_PACK) -> list[list[int]]:
    """Indices of `configs` grouped into packs: by kind, in order, each kind split into packs as even as
    possible, none above `max_pack`, and as many as whole rounds of the workers where there are runs
    enough (every worker gets a pack, and none waits alone for a last one)."""
    if not (isinstance(max_pack, int) and 1 <= max_pack <= MAX_PACK):
        raise ConfigError(f"pack size must be an integer in [1, {MAX_PACK}], got {max_pack!r}")
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(configs):
        groups.setdefault(_pack_key(c), []).append(i)
    workers = math.ceil(jobs / len(groups))  # per kind
    packs = []
    for members in groups.values():
        count = max(math.ceil(len(members) / max_pack), min(len(members), workers))
        count = min(len(members), math.ceil(count / workers) * workers)  # whole rounds of the workers
        size = math.ceil(len(members) / count)
        packs += [members[k:k + size] for k in range(0, len(members), size)]
    return packs


class AttackPack:
    """Attack runs `runs` ([(config, folder), ...]) in one pack; see the module docstring."""

    def __init__(self, runs: list[tuple[AttackConfig, Path]], rerun_every: int | None = None,
                 nthread: int = 1) -> None:
        configs = [c for c, _ in runs]
        check_packable(configs)
        self.engine = RunEngine(configs, nthread)
        self.runs = [AttackRun(config, out, rerun_every, member=(self.engine, i))
                     for i, (config, out) in enumerate(runs)]

    @property
    def arenas(self) -> ArenaPack:
        """The runs' arenas, on one Batch."""
        return self.engine.arenas

    @property
    def adversaries(self) -> methods.Pack:
        """The runs' adversaries, collecting together."""
        return self.engine.adversaries

    @property
    def done(self) -> bool:
        return all(run.done for run in self.runs)

    def collect(self) -> None:
        """One collect of every run not done; the others stand still."""
        self.engine.collect(self.runs)

    def run(self, progress: bool = True, stop_after: int | None = None,
            should_stop: Callable[[], bool] | None = None) -> bool:
        """Run every run until done (True), or stop as `AttackRun.run` does (False; each folder resumes)."""
        return run_until_done(self.runs, self.collect, f"pack of {len(self.runs)} runs", progress, stop_after,
                              should_stop)
