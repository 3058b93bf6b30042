"""`mjarl bench`: control steps per second of each layer of the closed loop, measured in one run on the
same model and world count, each as a ratio to the physics alone (b):

    (a) bare mj_step loop, one world        (b) mujoco.batch.Batch physics only, N worlds
    (c) the batched core: + lead limits, controller, observations
    (d) (c) + follower (IL) and adversary inference     (e) (d) + A2C updates (an attack run)

The machine is shared and noisy: compare ratios within one run, not absolute rates across runs.
"""

from __future__ import annotations

import copy
import os
import resource
import time

import mujoco
import numpy as np
import torch

from mjarl import suite
from mjarl.core import EpisodeStart, SimArrays, WorldBatch, write_start
from mjarl.vehicle import load_highway

TASK = ("highway", "attack_17_30")


def _start(n: int, spec) -> EpisodeStart:
    rng = np.random.default_rng(0)
    return EpisodeStart(friction=rng.choice(spec.friction_values, n), speed_mps=rng.uniform(20, 28, n),
                        gap_m=np.full(n, 50.0))


def _rate(step, per_call: int, seconds: float) -> float:
    """Control steps per second of `step()`, which advances `per_call` world control steps."""
    step()  # warm up
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(16):
            step()
        calls += 16
    return calls * per_call / (time.perf_counter() - start)


def bare(spec, seconds: float) -> float:
    """(a) one world, `mj_step` in a Python loop."""
    model = copy.copy(load_highway().model)
    data = mujoco.MjData(model)
    write_start(load_highway(), SimArrays.of_mjdata(model, data), np.array([0]), _start(1, spec))
    return _rate(lambda: mujoco.mj_step(model, data, spec.substeps), 1, seconds)


def layers(spec, n: int, seconds: float, nthread: int = 1) -> dict[str, float]:
    """(b) to (e) for n worlds."""
    from mjarl.a2c import A2C
    from mjarl.arena import Arena

    worlds = WorldBatch(spec, n, nthread=nthread)
    worlds.reset(np.arange(n), _start(n, spec))
    commands = np.random.default_rng(1).uniform(-1, 1, size=(2, n))
    rates = {"b": _rate(lambda: worlds.batch.step(nstep=spec.substeps), n, seconds),
             "c": _rate(lambda: worlds.step(commands[0], commands[1]), n, seconds)}
    arena = Arena(spec, n, seed=0, nthread=nthread)
    agent = A2C(arena, seed=0)
    state = agent.actor.initial_state(n)

    def inference_step():
        nonlocal state
        with torch.no_grad():
            mu, _, state = agent.actor(agent.obs[None], state)
        result = arena.step(agent.to_accel(mu[0].numpy().astype(np.float64)))
        if (result.terminated | result.truncated).any():
            arena.reset(np.flatnonzero(result.terminated | result.truncated))

    rates["d"] = _rate(inference_step, n, seconds)
    rates["e"] = _rate(agent.collect_and_update, n * agent.config.n_steps, seconds)
    return rates


def run(worlds=(1, 16, 64, 256), seconds: float = 2.0, nthread: int = 1) -> str:
    """The table, as text."""
    torch.set_num_threads(1)
    spec = suite.get_spec(*TASK, follower="il")
    a = bare(spec, seconds)
    lines = [f"mjarl bench: {os.cpu_count()} cores, mujoco {mujoco.__version__}, {spec.substeps} substeps of "
             f"{spec.physics_timestep_s * 1000:g} ms per control step, follower il, {nthread} Batch thread(s)",
             f"{'N':>5} {'(a) bare':>10} {'(b) physics':>12} {'(c) core':>10} {'(d) +nets':>10} {'(e) +A2C':>10}"
             f"   ratios to (b): a, c, d, e   peak MiB"]
    for n in worlds:
        r = layers(spec, n, seconds, nthread)
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        lines.append(f"{n:>5} {a:>10,.0f} {r['b']:>12,.0f} {r['c']:>10,.0f} {r['d']:>10,.0f} {r['e']:>10,.0f}"
                     f"   {a / r['b']:.2f} {r['c'] / r['b']:.2f} {r['d'] / r['b']:.2f} {r['e'] / r['b']:.2f}"
                     f"   {peak:,.0f}")
    return "\n".join(lines)
