"""`mjarl bench`: control steps per second of each layer of the closed loop, measured in one run on the
same model, world count and physics workload, each as a ratio to the physics alone (b):

    (a) bare mj_step loop, one world        (b) mujoco.batch.Batch physics only, N worlds
    (c) the batched core: + lead limits, controller, observations
    (d) (c) + follower (IL) and adversary inference     (e) (d) + A2C updates: an attack run

The cost of a MuJoCo step depends on the state: a braking or skidding car adds friction-loss and slip
constraints, and a closed-loop attack brakes far more than cars left to roll (measured here: full
braking makes a step about 1.6x dearer than coasting). So each round runs one rollout of (e), recording
before every physics step each world's state and brake/road arrays, and then re-simulates exactly those
steps through (b), (c), (d) and (a) (`Recording.restore`): each ratio prices the layers above the
physics on the same workload, and, the rounds being interleaved, under the same machine conditions.

The machine is shared and noisy: compare ratios within one run, not absolute rates across runs.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import resource
import tempfile
import time

import mujoco
import numpy as np
import torch

from mjarl.errors import ConfigError
from mjarl.learn.a2c import scale_obs
from mjarl.nn import stacked
from mjarl.sim.core import WorldBatch
from mjarl.sim.spec import LEGACY_PHYSICS
from mjarl.sim.vehicle import UD_ACCEL_CMD, load_highway
from mjarl.testing import methods

FOLLOWER = "il"


@dataclasses.dataclass
class Recording:
    """What each physics step of a run started from, in every world: one entry per control step."""

    state: list[np.ndarray] = dataclasses.field(default_factory=list)  # (N, nstate): qpos, qvel, ctrl, ...
    frictionloss: list[np.ndarray] = dataclasses.field(default_factory=list)  # (N, nv): the brakes
    pair_friction: list[np.ndarray] = dataclasses.field(default_factory=list)  # (N, npair, 5): the road
    lead_cmd: list[np.ndarray] = dataclasses.field(default_factory=list)  # (N,) after the lead's limits
    follower_cmd: list[np.ndarray] = dataclasses.field(default_factory=list)

    def restore(self, worlds: WorldBatch, k: int) -> None:
        """Put every world of `worlds` where step k of the recording started."""
        worlds.batch.state[:] = self.state[k]
        worlds.sim.dof_frictionloss[:] = self.frictionloss[k]
        worlds.sim.pair_friction[:] = self.pair_friction[k]

    def __len__(self) -> int:
        return len(self.state)

    def capture(self, worlds: WorldBatch) -> None:
        """Record where every world's coming physics step starts (a `WorldBatch.before_physics` hook)."""
        sim = worlds.sim
        self.state.append(worlds.batch.state.copy())
        self.frictionloss.append(sim.dof_frictionloss.copy())
        self.pair_friction.append(sim.pair_friction.copy())
        self.lead_cmd.append(sim.userdata[:, UD_ACCEL_CMD["lead"]].copy())
        self.follower_cmd.append(sim.userdata[:, UD_ACCEL_CMD["follower"]].copy())

    def clear(self) -> None:
        for field in dataclasses.fields(self):
            getattr(self, field.name).clear()


class _Layers:
    """The five layers of one world count, measured in paired rounds: each round runs one rollout of (e),
    recording its physics steps, then re-simulates exactly those steps through (b), (c), (d) and (a). On a
    shared, noisy machine every layer thus sees the same conditions, and the ratios stay meaningful."""

    def __init__(self, n: int, nthread: int, out: str):
        from mjarl.episodes.arena import Arena
        from mjarl.learn.a2c import A2C
        from mjarl.testing.attack import AttackConfig, AttackRun

        self.n = n
        config = AttackConfig(follower=FOLLOWER, worlds=n, episodes=10**9, checkpoint_every=10**9,
                              adversary=methods.reference().name)
        self.run = AttackRun(config, out, nthread=nthread)
        self.recording = Recording()
        self.run.collect()  # allocations
        self.run.arena.worlds.before_physics = self.recording.capture
        spec = self.run.spec
        self.arena = Arena(spec, n, seed=0, nthread=nthread)  # where (b) to (d) re-simulate
        self.networks = A2C(self.arena, seed=0)
        self.lstm_state = (np.zeros((1, n, self.networks.config.lstm)), np.zeros((1, n, self.networks.config.lstm)))
        self.substeps = spec.substeps
        self.model = copy.copy(load_highway().model)
        self.model.opt.timestep = spec.physics_timestep_s
        self.data = mujoco.MjData(self.model)
        self.seconds = dict.fromkeys("abcde", 0.0)
        self.steps = 0

    def e(self):
        self.run.collect()

    def b(self, k):
        worlds = self.arena.worlds
        self.recording.restore(worlds, k)
        worlds.batch.step(nstep=self.substeps)

    def c(self, k):
        worlds, rec = self.arena.worlds, self.recording
        rec.restore(worlds, k)
        worlds.step(rec.lead_cmd[k], rec.follower_cmd[k])

    def d(self, k):  # both networks run as in an attack; the recorded commands are applied
        worlds, rec = self.arena.worlds, self.recording
        rec.restore(worlds, k)
        obs = worlds.observe()
        self.arena.driver.act(obs)
        _, _, self.lstm_state, _ = stacked.Actor.forward(self.networks.actor, scale_obs(obs.agent_vector())[None, None],
                                                         self.lstm_state)
        worlds.step(rec.lead_cmd[k], rec.follower_cmd[k])

    def a(self, k):  # the batch's worlds one after another on one MjData
        rec, model, data = self.recording, self.model, self.data
        for world in range(self.n):
            mujoco.mj_setState(model, data, rec.state[k][world], mujoco.mjtState.mjSTATE_INTEGRATION)
            model.dof_frictionloss[:] = rec.frictionloss[k][world]
            model.pair_friction[:] = rec.pair_friction[k][world]
            mujoco.mj_step(model, data, self.substeps)

    def round(self):
        """One rollout of (e), then its physics steps through (b), (c), (d) and (a)."""
        self.recording.clear()
        start = time.perf_counter()
        self.e()
        self.seconds["e"] += time.perf_counter() - start
        for layer in "bcda":
            step = getattr(self, layer)
            start = time.perf_counter()
            for k in range(len(self.recording)):
                step(k)
            self.seconds[layer] += time.perf_counter() - start
        self.steps += len(self.recording) * self.n

    def rates(self) -> dict[str, float]:
        """Control steps per second of each layer so far."""
        return {layer: self.steps / s for layer, s in self.seconds.items()}


def layers(n: int, seconds: float, nthread: int = 1, min_rounds: int = 2) -> dict[str, float]:
    """(a) to (e) for n worlds, in paired rounds for about `seconds` of wall time (at least `min_rounds`)."""
    with tempfile.TemporaryDirectory() as out:
        bench = _Layers(n, nthread, out)
        bench.round()  # warm-up, not counted
        bench.seconds, bench.steps = dict.fromkeys("abcde", 0.0), 0
        start, rounds = time.perf_counter(), 0
        while rounds < min_rounds or time.perf_counter() - start < seconds:
            bench.round()
            rounds += 1
        return bench.rates()


def _spec():
    from mjarl.sim import tasks

    return tasks.get_spec("highway", "attack_17_30", follower=FOLLOWER)


def run(worlds=(1, 16, 64, 256), seconds: float = 2.0, nthread: int = 1) -> str:
    """The table, as text."""
    return "\n".join(table(worlds, seconds, nthread))


def table(worlds=(1, 16, 64, 256), seconds: float = 2.0, nthread: int = 1):
    """The table's lines, each world count's as soon as it is measured."""
    if not worlds or any(not isinstance(n, int) or n < 1 for n in worlds):
        raise ConfigError(f"world counts must be positive integers, got {list(worlds)}")
    if nthread < 1:
        raise ConfigError(f"threads must be >= 1, got {nthread}")
    torch.set_num_threads(1)
    spec = _spec()
    yield (
        f"mjarl bench: {os.cpu_count()} cores, mujoco {mujoco.__version__}, {spec.substeps} substeps of "
        f"{spec.physics_timestep_s * 1000:g} ms per control step, follower {FOLLOWER}, {nthread} Batch "
        "thread(s); (a)-(d) re-simulate the physics steps of (e)"
    )
    yield (
        f"{'N':>5} {'(a) bare':>10} {'(b) physics':>12} {'(c) core':>10} {'(d) +nets':>10} {'(e) attack':>11}"
        "   ratios to (b): a, c, d, e   peak MiB"
    )
    for n in worlds:
        r = layers(n, seconds, nthread)
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        ratios = " ".join(f"{r[k] / r['b']:.2f}" for k in "acde")
        yield (
            f"{n:>5} {r['a']:>10,.0f} {r['b']:>12,.0f} {r['c']:>10,.0f} {r['d']:>10,.0f} {r['e']:>11,.0f}"
            f"   {ratios}   {peak:,.0f}"
        )


def _rss_mib() -> float:
    """This process's resident memory now, MiB (Linux; 0 where /proc is missing)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return 0.0


def grid(learners: int = 16, worlds: int = 16, seconds: float = 20.0, adversary: str | None = None):
    """`mjarl bench --grid`: the grid's real workload (`learners` attack runs of `worlds` worlds each, the
    paper's method by default, followers il and rl in turn, the paper's four ranges in turn) in two
    configurations, measured in interleaved rounds on one core: every run alone on a Batch of its own with
    the legacy physics (5 ms, locking brakes: how campaigns ran before mjarl 0.3), and the runs packed
    into one Batch with the default physics (40 ms, anti-lock brakes); between them, the runs packed with
    the legacy physics, which splits the gain into packing's and the physics'. Yields the table's lines,
    ending with the ratio."""
    from mjarl.experiments.campaign import PAPER_SPEED_RANGES
    from mjarl.testing.attack import AttackConfig, AttackRun
    from mjarl.testing.packing import MAX_PACK, AttackPack

    if not (isinstance(learners, int) and 1 <= learners <= MAX_PACK) or not (isinstance(worlds, int) and worlds >= 1):
        raise ConfigError(f"--grid needs 1 to {MAX_PACK} learners and >= 1 worlds, got {learners} and {worlds}")
    torch.set_num_threads(1)
    spec = _spec()
    configs = [AttackConfig(follower=("il", "rl")[i % 2], lead_speed_mps=PAPER_SPEED_RANGES[(i // 2) % 4], seed=i,
                            episodes=10**9, worlds=worlds, checkpoint_every=10**9,
                            adversary=adversary or methods.reference().name)
               for i in range(learners)]
    legacy = [dataclasses.replace(c, physics=LEGACY_PHYSICS) for c in configs]
    yield (f"mjarl bench --grid: {os.cpu_count()} cores, mujoco {mujoco.__version__}, "
           f"{learners} `{configs[0].adversary}` runs "
           f"of {worlds} worlds, episodes of {spec.episode_s:g} s, one core; interleaved rounds, ~{seconds:g} s")
    keys = ("alone", "packed_legacy", "packed")
    with tempfile.TemporaryDirectory() as tmp:
        memory, runs = {}, {}
        for key, group in (("alone", legacy), ("packed_legacy", legacy), ("packed", configs)):
            before = _rss_mib()
            if key == "alone":
                runs[key] = [AttackRun(c, f"{tmp}/{key}_{i}") for i, c in enumerate(group)]
            else:
                runs[key] = AttackPack([(c, f"{tmp}/{key}_{i}") for i, c in enumerate(group)])
            memory[key] = _rss_mib() - before
        steps = dict.fromkeys(keys, 0)
        spent = dict.fromkeys(keys, 0.0)
        physics = dict.fromkeys(keys, 0.0)  # of `spent`, the time inside Batch.step
        counting = [False]
        batches = [("alone", run.arena.worlds.batch) for run in runs["alone"]]
        batches += [(key, runs[key].arenas.physics.batch) for key in keys[1:]]
        for key, batch in batches:
            batch.step = _timed(batch.step, physics, key, counting)
        chunk = learners * worlds * _collect_steps(runs["alone"][0])

        def one_round(count: bool) -> None:
            counting[0] = count
            for key in keys:
                t = time.perf_counter()
                for collect in ([run.collect for run in runs[key]] if key == "alone" else [runs[key].collect]):
                    collect()
                if count:
                    spent[key] += time.perf_counter() - t
                    steps[key] += chunk

        one_round(count=False)  # warm-up
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            one_round(count=True)
        specs = {"alone": runs["alone"][0].spec, **{key: runs[key].runs[0].spec for key in keys[1:]}}
    per_hour = {k: steps[k] / spent[k] * 3600 / spec.episode_steps for k in keys}
    yield (f"{'configuration':<44} {'episodes/core-hour':>19} {'world-steps/s':>14} {'physics share':>14} "
           f"{'overhead us/learner-step':>25} {'RSS added MiB':>14}")
    for key in keys:
        physics_name = f"{specs[key].brakes} {specs[key].physics_timestep_s * 1000:g} ms"
        label = f"one learner per Batch, {physics_name}" if key == "alone" else f"{learners} packed, {physics_name}"
        learner_steps = steps[key] / worlds  # control steps summed over learners
        overhead_us = (spent[key] - physics[key]) / learner_steps * 1e6
        yield (f"{label:<44} {per_hour[key]:>19,.0f} {steps[key] / spent[key]:>14,.0f} "
               f"{physics[key] / spent[key]:>14.2f} {overhead_us:>25,.0f} {memory[key]:>14,.0f}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    yield (f"packing alone: {per_hour['packed_legacy'] / per_hour['alone']:.2f}x; the new physics on top: "
           f"{per_hour['packed'] / per_hour['packed_legacy']:.2f}x")
    yield f"ratio packed / alone: {per_hour['packed'] / per_hour['alone']:.2f}   (peak memory {peak:,.0f} MiB)"


def _timed(step, seconds: dict, key: str, counting: list):
    """`step` (a Batch's), adding its wall time to seconds[key] while counting[0]."""

    def timed(*args, **kwargs):
        t = time.perf_counter()
        step(*args, **kwargs)
        if counting[0]:
            seconds[key] += time.perf_counter() - t

    return timed


def _collect_steps(run) -> int:
    """Control steps one collect of a run takes in each world."""
    return run.adversary.steps_per_collect
