"""`mjarl drive`: one episode of a task with the built-in drivers in both seats, as a summary and a trace."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from mjarl.errors import MjarlError

if TYPE_CHECKING:
    from mjarl.sim.spec import TaskSpec


def drive(task: str, seconds: float, seed: int, progress: bool = True,
          follower: str | None = None) -> tuple[dict, dict]:
    """One episode of `task` with the built-in drivers in both seats (the task's follower, by default the
    reference, or `follower`, any name `mjarl.agents.followers.load` takes; the task's scripted lead).

    Returns a summary (friction, start speed, min and mean t_h, min gap, max closing speed, collision and
    its time, simulated seconds) and the episode's trace (`mjarl.episodes.trace`).
    """
    from tqdm import tqdm

    from mjarl.episodes.arena import Arena, other_driver
    from mjarl.episodes.trace import TraceRecorder
    from mjarl.sim import tasks

    if not (np.isfinite(seconds) and seconds > 0):
        raise MjarlError(f"--seconds must be a positive number, got {seconds}")
    spec = tasks.parse_task(task)
    chosen = {"follower": follower} if follower else {}
    spec = dataclasses.replace(spec, episode_s=min(seconds, spec.episode_s), **chosen)
    arena = Arena(spec, 1, seed=seed)
    # The agent's seat gets the built-in driver of that car too.
    agent = other_driver(dataclasses.replace(spec, agent="follower" if spec.agent == "lead" else "lead"))
    obs = arena.reset()
    agent.reset(np.array([0]), [np.random.default_rng([seed, 7])])
    recorder = TraceRecorder()
    recorder.record(0.0, obs, arena.worlds.sim.qpos)
    collision_t = None
    for k in tqdm(range(1, spec.episode_steps + 1), desc=spec.full_name, unit="step", disable=not progress,
                  leave=False):
        step = arena.step(agent.act(obs))
        obs = step.obs
        recorder.record(k * spec.control_timestep_s, obs, arena.worlds.sim.qpos, step.lead_cmd_mps2[0],
                        step.follower_cmd_mps2[0], step.reward[0])
        if step.terminated[0]:
            collision_t = k * spec.control_timestep_s
            break
        if step.truncated[0]:
            break
    trace = recorder.result()
    return _summary(spec, seed, float(arena.start_speed_mps[0]), trace, collision_t), trace


def _summary(spec: TaskSpec, seed: int, start_speed_mps: float, trace: dict, collision_t: float | None) -> dict:
    """The figures `drive` reports of its episode (from the first step on: the start is set, not driven)."""
    after_start = slice(1, None)
    return {"task": spec.full_name, "follower": spec.follower, "seed": seed, "friction": trace["friction"],
            "start_speed_mps": start_speed_mps, "simulated_s": float(trace["time_s"][-1]),
            "min_headway_s": float(trace["headway_s"][after_start].min()),
            "mean_headway_s": float(trace["headway_s"][after_start].mean()),
            "min_gap_m": float(trace["gap_m"][after_start].min()),
            "max_closing_speed_mps": float(max(0.0, -trace["relative_speed_mps"][after_start].min())),
            "collision": collision_t is not None, "collision_time_s": collision_t}
