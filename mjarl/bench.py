"""`mjarl bench`: control steps per second of each layer of the closed loop, measured in one run on the
same model, world count and physics workload, each as a ratio to the physics alone (b):

    (a) bare mj_step loop, one world        (b) mujoco.batch.Batch physics only, N worlds
    (c) the batched core: + lead limits, controller, observations
    (d) (c) + follower (IL) and adversary inference     (e) (d) + A2C updates: an attack run

The cost of a MuJoCo step depends on the state: a braking or skidding car adds friction-loss and slip
constraints, and a closed-loop attack brakes far more than cars left to roll (measured here: full
braking makes a step about 1.6x dearer than coasting). So (e) runs first and records, before every
physics step, each world's state and brake/road arrays; (a) to (d) then re-simulate exactly those
steps (`Recording.restore`), so each ratio prices the layers above the physics, not a lighter workload.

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

from mjarl.core import WorldBatch
from mjarl.vehicle import UD_ACCEL_CMD, load_highway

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


class _RecordingBatch:
    """A `mujoco.batch.Batch` stand-in that records each step's starting point into a `Recording`."""

    def __init__(self, worlds: WorldBatch, recording: Recording):
        self._worlds, self._batch, self._recording = worlds, worlds.batch, recording

    def step(self, nstep: int):
        rec, sim = self._recording, self._worlds.sim
        rec.state.append(self._batch.state.copy())
        rec.frictionloss.append(sim.dof_frictionloss.copy())
        rec.pair_friction.append(sim.pair_friction.copy())
        rec.lead_cmd.append(sim.userdata[:, UD_ACCEL_CMD["lead"]].copy())
        rec.follower_cmd.append(sim.userdata[:, UD_ACCEL_CMD["follower"]].copy())
        return self._batch.step(nstep=nstep)

    def __getattr__(self, name):
        return getattr(self._batch, name)


def _rate(step, per_call: int, seconds: float, calls_max: int | None = None) -> float:
    """Control steps per second of `step(k)` (k = 0, 1, ...), which advances `per_call` world control steps."""
    step(0)  # warm up
    calls, start = 1, time.perf_counter()
    while time.perf_counter() - start < seconds:
        step(calls if calls_max is None else calls % calls_max)
        calls += 1
    return (calls - 1) * per_call / (time.perf_counter() - start)


def attack(n: int, seconds: float, nthread: int, recording: Recording | None = None) -> float:
    """(e): an attack run (A2C training with its per-episode bookkeeping) in a scratch folder, recording
    its physics steps into `recording`."""
    from mjarl.attack import AttackConfig, AttackRun

    with tempfile.TemporaryDirectory() as out:
        run = AttackRun(AttackConfig(follower=FOLLOWER, worlds=n, episodes=10**9, checkpoint_every=10**9), out,
                        nthread=nthread)
        agent = run.agent
        agent.collect_and_update(on_step=run._on_step, on_reset=run._on_reset)  # first calls allocate
        if recording is not None:
            run.arena.worlds.batch = _RecordingBatch(run.arena.worlds, recording)
        return _rate(lambda _: agent.collect_and_update(on_step=run._on_step, on_reset=run._on_reset),
                     n * agent.config.n_steps, seconds)


def layers(n: int, seconds: float, nthread: int = 1) -> dict[str, float]:
    """(a) to (e) for n worlds, (a) to (d) on the physics steps that (e) recorded."""
    from mjarl.a2c import A2C
    from mjarl.arena import Arena

    recording = Recording()
    rates = {"e": attack(n, seconds, nthread, recording)}
    frames = len(recording)
    arena = Arena(_spec(), n, seed=0, nthread=nthread)
    worlds = arena.worlds
    agent = A2C(arena, seed=0)

    def physics(k):
        recording.restore(worlds, k)
        worlds.batch.step(nstep=worlds.spec.substeps)

    def core(k):
        recording.restore(worlds, k)
        worlds.step(recording.lead_cmd[k], recording.follower_cmd[k])

    state = agent.actor.initial_state(n)

    def with_networks(k):  # the networks' outputs are computed as in a run; the recorded commands are applied
        nonlocal state
        recording.restore(worlds, k)
        obs = worlds.observe()
        arena.driver.act(obs)
        with torch.no_grad():
            _, _, state = agent.actor(torch.from_numpy(obs.agent_vector())[None], state)
        worlds.step(recording.lead_cmd[k], recording.follower_cmd[k])

    rates["b"] = _rate(physics, n, seconds, frames)
    rates["c"] = _rate(core, n, seconds, frames)
    rates["d"] = _rate(with_networks, n, seconds, frames)
    rates["a"] = bare(recording, seconds)
    return rates


def bare(recording: Recording, seconds: float) -> float:
    """(a): the recorded steps one world at a time, in the batch's order, on one MjData with `mj_step` in a
    Python loop."""
    spec = _spec()
    model = copy.copy(load_highway().model)
    model.opt.timestep = spec.physics_timestep_s
    data = mujoco.MjData(model)
    kind = mujoco.mjtState.mjSTATE_INTEGRATION
    n = recording.state[0].shape[0]

    def step(k):
        frame, world = divmod(k, n)
        mujoco.mj_setState(model, data, recording.state[frame][world], kind)
        model.dof_frictionloss[:] = recording.frictionloss[frame][world]
        model.pair_friction[:] = recording.pair_friction[frame][world]
        mujoco.mj_step(model, data, spec.substeps)

    return _rate(step, 1, seconds, len(recording) * n)


def _spec():
    from mjarl import suite

    return suite.get_spec("highway", "attack_17_30", follower=FOLLOWER)


def run(worlds=(1, 16, 64, 256), seconds: float = 2.0, nthread: int = 1) -> str:
    """The table, as text."""
    torch.set_num_threads(1)
    spec = _spec()
    lines = [f"mjarl bench: {os.cpu_count()} cores, mujoco {mujoco.__version__}, {spec.substeps} substeps of "
             f"{spec.physics_timestep_s * 1000:g} ms per control step, follower {FOLLOWER}, {nthread} Batch "
             "thread(s); (a)-(d) re-simulate the physics steps of (e)",
             f"{'N':>5} {'(a) bare':>10} {'(b) physics':>12} {'(c) core':>10} {'(d) +nets':>10} {'(e) attack':>11}"
             f"   ratios to (b): a, c, d, e   peak MiB"]
    for n in worlds:
        r = layers(n, seconds, nthread)
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        lines.append(f"{n:>5} {r['a']:>10,.0f} {r['b']:>12,.0f} {r['c']:>10,.0f} {r['d']:>10,.0f} {r['e']:>11,.0f}"
                     f"   {r['a'] / r['b']:.2f} {r['c'] / r['b']:.2f} {r['d'] / r['b']:.2f} {r['e'] / r['b']:.2f}"
                     f"   {peak:,.0f}")
    return "\n".join(lines)
