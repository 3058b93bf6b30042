"""Tasks loaded the dm_control way: `load(domain_name, task_name, task_kwargs, environment_kwargs)`.

    from mjarl import suite
    env = suite.load("highway", "attack_17_30", task_kwargs={"random": 0})
    timestep = env.reset()

Every task comes from a `tasks/<domain>.toml` table; `task_kwargs` override its `TaskSpec` fields
(plus `random`, the seed), `environment_kwargs` go to `dm_control.rl.control.Environment`.
"""

from __future__ import annotations

import dataclasses

from dm_control.rl import control

from mjarl import spec as _spec
from mjarl.suite.highway import HighwayPhysics, HighwayTask

_SPECS = _spec.load_all()

ALL_TASKS: tuple[tuple[str, str], ...] = tuple(
    (domain, task) for domain, tasks in _SPECS.items() for task in tasks)
"""Every (domain_name, task_name)."""


def _tagged(tag: str) -> tuple[tuple[str, str], ...]:
    return tuple((d, t) for d, t in ALL_TASKS if tag in _SPECS[d][t].tags)


TAGS: dict[str, tuple[tuple[str, str], ...]] = {
    tag: _tagged(tag) for tag in sorted({tag for d, t in ALL_TASKS for tag in _SPECS[d][t].tags})}
"""Tag -> tasks carrying it."""
ADVERSARIAL_TASKS = TAGS.get("adversarial", ())
"""The adversary's view: the agent drives the lead car."""
PAPER_TASKS = TAGS.get("paper", ())
"""The four lead speed ranges of Kuutti et al. (2020)."""
FOLLOWER_TASKS = TAGS.get("follower", ())
"""The follower's view: the agent drives the follower behind a built-in lead."""


def get_spec(domain_name: str, task_name: str, **overrides) -> _spec.TaskSpec:
    """The task's spec with `overrides` of its fields; a clear error for unknown names."""
    if domain_name not in _SPECS:
        raise ValueError(f"unknown domain {domain_name!r}; available domains: {sorted(_SPECS)}")
    tasks = _SPECS[domain_name]
    if task_name not in tasks:
        raise ValueError(f"unknown task {task_name!r} in domain {domain_name!r}; available tasks: "
                         f"{sorted(tasks)}")
    spec = tasks[task_name]
    fields = {f.name for f in dataclasses.fields(spec)} - {"domain", "name"}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown task_kwargs {unknown}; TaskSpec fields: {sorted(fields)}")
    return dataclasses.replace(spec, **overrides) if overrides else spec


def parse_task(name: str, **overrides) -> _spec.TaskSpec:
    """A spec from "domain/task", with `overrides` of its fields."""
    domain, sep, task = name.partition("/")
    if not sep:
        raise ValueError(f"task must be given as DOMAIN/TASK, got {name!r}; available: "
                         f"{[f'{d}/{t}' for d, t in ALL_TASKS]}")
    return get_spec(domain, task, **overrides)


def load(domain_name: str, task_name: str, task_kwargs: dict | None = None,
         environment_kwargs: dict | None = None) -> control.Environment:
    """A dm_env environment for the task (a `dm_control.rl.control.Environment`)."""
    task_kwargs = dict(task_kwargs or {})
    seed = task_kwargs.pop("random", None)
    spec = get_spec(domain_name, task_name, **task_kwargs)
    physics = HighwayPhysics.for_spec(spec)
    task = HighwayTask(spec, random=seed)
    kwargs = {"time_limit": spec.episode_s, "control_timestep": spec.control_timestep_s,
              "legacy_step": False, **(environment_kwargs or {})}
    return control.Environment(physics, task, **kwargs)


__all__ = ["load", "get_spec", "parse_task", "ALL_TASKS", "TAGS", "ADVERSARIAL_TASKS", "PAPER_TASKS",
           "FOLLOWER_TASKS", "HighwayPhysics", "HighwayTask"]
