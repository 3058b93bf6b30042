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
from mjarl.sim.kernels import UD_ACCEL_CMD
from mjarl.sim.spec import LEGACY_PHYSICS
from mjarl.sim.vehicle import load_highway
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


USER_METHODS = ("paper", "a2c", "strong")
"""The methods of `grid`'s second block: the paper's A2C, the learned `a2c` and the default."""
MLP_LABEL = "TS MLP"
"""`grid`'s name for its TorchScript follower (`_save_mlp_follower`): a user's model loaded by file path."""


def grid(learners: int = 16, worlds: int = 16, seconds: float = 20.0, adversary: str | None = None):
    """`mjarl bench --grid`: the grid's real workload (`learners` attack runs of `worlds` worlds each, the
    paper's method by default, followers il and rl in turn, the paper's four ranges in turn) in two
    configurations, measured in interleaved rounds on one core: every run alone on a Batch of its own with
    the legacy physics (5 ms, locking brakes: how campaigns ran before mjarl 0.3), and the runs packed
    into one Batch with the default physics (40 ms, anti-lock brakes); between them, the runs packed with
    the legacy physics, which splits the gain into packing's and the physics'.

    Then what users run, at the default physics (abs 40 ms): `paper` and `strong`, each against the `rl`
    follower and against a TorchScript MLP follower file (`_save_mlp_follower`, 4-64-64-1), each alone
    (every run on a Batch of its own) and packed, all eight measured in interleaved rounds of their own
    for 8/3 `seconds` (each configuration gets the share of the first block's). The MLP file lives in a
    temporary folder; building configs trusts nothing (`mjarl.agents.naming`), so no trust list is written.

    Yields the table's lines, ending with the first block's split of the gain and its ratio (`paper`
    packed abs 40 ms against one learner per Batch at locking 5 ms), whose peak memory is the process's
    after the first block."""
    from mjarl.experiments.campaign import PAPER_SPEED_RANGES
    from mjarl.testing.attack import AttackConfig
    from mjarl.testing.packing import MAX_PACK

    if not (isinstance(learners, int) and 1 <= learners <= MAX_PACK) or not (isinstance(worlds, int) and worlds >= 1):
        raise ConfigError(f"--grid needs 1 to {MAX_PACK} learners and >= 1 worlds, got {learners} and {worlds}")
    torch.set_num_threads(1)
    spec = _spec()

    def configs_of(method: str, followers=("il", "rl")) -> list[AttackConfig]:
        return [AttackConfig(follower=followers[i % len(followers)], lead_speed_mps=PAPER_SPEED_RANGES[(i // 2) % 4],
                             seed=i, episodes=10**9, worlds=worlds, checkpoint_every=10**9, adversary=method)
                for i in range(learners)]

    configs = configs_of(adversary or methods.reference().name)
    legacy = [dataclasses.replace(c, physics=LEGACY_PHYSICS) for c in configs]
    yield (f"mjarl bench --grid: {os.cpu_count()} cores, mujoco {mujoco.__version__}, "
           f"{learners} `{configs[0].adversary}` runs "
           f"of {worlds} worlds, episodes of {spec.episode_s:g} s, one core; interleaved rounds, ~{seconds:g} s")
    keys = ("alone", "packed_legacy", "packed")
    with tempfile.TemporaryDirectory() as tmp:
        groups = {"alone": (legacy, False), "packed_legacy": (legacy, True), "packed": (configs, True)}
        runs, memory = _build(groups, f"{tmp}/")
        steps, spent, physics = _measure(runs, seconds, learners * worlds)
        specs = {key: _runs_of(runs[key])[0].spec for key in keys}
        per_hour = {k: steps[k] / spent[k] * 3600 / spec.episode_steps for k in keys}
        yield _HEADER
        for key in keys:
            physics_name = f"{specs[key].brakes} {specs[key].physics_timestep_s * 1000:g} ms"
            label = f"one learner per Batch, {physics_name}" if key == "alone" else f"{learners} packed, {physics_name}"
            yield _row(label, per_hour[key], steps[key], spent[key], physics[key], worlds, memory[key])
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        # the first block's runs stay alive (idle), so that the second's "RSS added" is memory it added
        yield from _users(learners, worlds, seconds * 8 / 3, configs_of, spec.episode_steps, f"{tmp}/users_")
    yield (f"packing alone: {per_hour['packed_legacy'] / per_hour['alone']:.2f}x; the new physics on top: "
           f"{per_hour['packed'] / per_hour['packed_legacy']:.2f}x")
    yield f"ratio packed / alone: {per_hour['packed'] / per_hour['alone']:.2f}   (peak memory {peak:,.0f} MiB)"


_HEADER = (f"{'configuration':<44} {'episodes/core-hour':>19} {'world-steps/s':>14} {'physics share':>14} "
           f"{'overhead us/learner-step':>25} {'RSS added MiB':>14}")


def _row(label: str, per_hour: float, steps: int, spent: float, physics: float, worlds: int,
         memory: float) -> str:
    """One configuration's line of the table."""
    learner_steps = steps / worlds  # control steps summed over learners
    overhead_us = (spent - physics) / learner_steps * 1e6
    return (f"{label:<44} {per_hour:>19,.0f} {steps / spent:>14,.0f} "
            f"{physics / spent:>14.2f} {overhead_us:>25,.0f} {memory:>14,.0f}")


def _users(learners: int, worlds: int, seconds: float, configs_of, episode_steps: int, tmp: str):
    """`grid`'s second block: `paper` and `strong` against `rl` and a TorchScript MLP, alone and packed, at
    the default physics, in folders and files named `tmp` + ...; its lines."""
    mlp = _save_mlp_follower(f"{tmp}mlp.pt")  # built into configs, never named: the user's trust list stays as it was
    groups = {}
    for method in USER_METHODS:
        for follower in ("rl", mlp):
            for packed in (False, True):
                groups[(method, follower, packed)] = (configs_of(method, (follower,)), packed)
    runs, memory = _build(groups, tmp)
    physics_name = {key: f"{_runs_of(r)[0].spec.brakes} {_runs_of(r)[0].spec.physics_timestep_s * 1000:g} ms"
                    for key, r in runs.items()}
    steps, spent, physics = _measure(runs, seconds, learners * worlds)
    del runs
    yield (f"what users run: `paper` and `strong` against `rl` and a TorchScript MLP file ({MLP_LABEL}: 4-64-64-1), "
           f"{learners} runs of {worlds} worlds each, alone (each run on a Batch of its own) and packed; "
           f"interleaved rounds, ~{seconds:.3g} s")
    yield _HEADER
    for (method, follower, packed), name in physics_name.items():
        key = (method, follower, packed)
        who = f"{method} + {'rl' if follower == 'rl' else MLP_LABEL}"
        label = f"{who}, {learners} packed, {name}" if packed else f"{who}, alone, {name}"
        yield _row(label, steps[key] / spent[key] * 3600 / episode_steps, steps[key], spent[key], physics[key],
                   worlds, memory[key])


def _save_mlp_follower(path: str) -> str:
    """A TorchScript follower file as a user would write one (README: Testing your own follower): float32
    (N, 4) [v_f, a_f, v_rel, t_h] in, (N,) accelerations out, a 4-64-64-1 tanh MLP scripted with
    torch.jit.script. Its weights are seeded noise around a headway controller (hidden units 0-3 carry the
    positive and negative parts of t_h - 1.5 s and of v_rel through both layers), so that it drives, and
    brakes, like a follower rather than at random: the physics costs what it costs in an attack."""

    class Mlp(torch.nn.Module):
        def __init__(self):
            super().__init__()
            g = torch.Generator().manual_seed(26)
            self.first, self.second, self.out = torch.nn.Linear(4, 64), torch.nn.Linear(64, 64), torch.nn.Linear(64, 1)
            with torch.no_grad():
                for layer, fan_in in ((self.first, 4), (self.second, 64), (self.out, 64)):
                    layer.weight.copy_(0.01 * torch.randn(layer.weight.shape, generator=g) / fan_in**0.5)
                    layer.bias.zero_()
                self.first.weight[:4] = torch.tensor([[0, 0, 0, 1.0], [0, 0, 0, -1.0], [0, 0, 1.0, 0], [0, 0, -1.0, 0]])
                self.first.bias[:4] = torch.tensor([-1.5, 1.5, 0.0, 0.0])
                self.second.weight[:4, :4] = torch.eye(4)
                self.out.weight[0, :4] = torch.tensor([0.5, -0.5, 0.3, -0.3])

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            h = torch.relu(self.second(torch.relu(self.first(x))))
            return 3.0 * torch.tanh(self.out(h)).squeeze(-1)

    torch.jit.script(Mlp().eval()).save(path)
    return path


def _build(groups: dict, prefix: str) -> tuple[dict, dict]:
    """{key: (configs, packed)} -> ({key: [AttackRun, ...] or AttackPack}, {key: RSS added, MiB}), each run
    in the folder `prefix` + its configuration's name and its index."""
    from mjarl.testing.attack import AttackRun
    from mjarl.testing.packing import AttackPack

    runs, memory = {}, {}
    for n, (key, (group, packed)) in enumerate(groups.items()):
        before = _rss_mib()
        name = key if isinstance(key, str) else str(n)
        if packed:
            runs[key] = AttackPack([(c, f"{prefix}{name}_{i}") for i, c in enumerate(group)])
        else:
            runs[key] = [AttackRun(c, f"{prefix}{name}_{i}") for i, c in enumerate(group)]
        memory[key] = _rss_mib() - before
    return runs, memory


def _runs_of(runs) -> list:
    """The AttackRuns of a configuration: its list, or its pack's."""
    return runs if isinstance(runs, list) else runs.runs


def _measure(runs: dict, seconds: float, world_count: int) -> tuple[dict, dict, dict]:
    """Every configuration of `runs` ({key: [AttackRun, ...] alone or an AttackPack}) in interleaved rounds,
    one collect of every run per round, after one round of warm-up, until `seconds` have passed: {key: world
    control steps}, {key: seconds spent}, {key: of those, seconds inside Batch.step}."""
    keys = tuple(runs)
    steps = dict.fromkeys(keys, 0)
    spent = dict.fromkeys(keys, 0.0)
    physics = dict.fromkeys(keys, 0.0)  # of `spent`, the time inside Batch.step
    counting = [False]
    for key, r in runs.items():
        # a run alone is a pack of one: every configuration's physics is its engines' Batch steps
        for engine in {id(run.engine): run.engine for run in _runs_of(r)}.values():
            batch = engine.arenas.physics.batch
            batch.step = _timed(batch.step, physics, key, counting)
    chunk = {key: world_count * _collect_steps(_runs_of(r)[0]) for key, r in runs.items()}

    def one_round(count: bool) -> None:
        counting[0] = count
        for key in keys:
            t = time.perf_counter()
            for collect in ([run.collect for run in runs[key]] if isinstance(runs[key], list) else [runs[key].collect]):
                collect()
            if count:
                spent[key] += time.perf_counter() - t
                steps[key] += chunk[key]

    one_round(count=False)  # warm-up
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        one_round(count=True)
    return steps, spent, physics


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
