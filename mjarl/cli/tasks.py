"""`mjarl tasks`: the tasks, one line each."""

from __future__ import annotations

import argparse

from mjarl.cli import common


def register(subparsers: common.Subparsers) -> None:
    p = subparsers.add_parser("tasks", help="list the tasks as DOMAIN/TASK")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mjarl.sim import tasks

    for domain, task in tasks.ALL_TASKS:
        spec = tasks.get_spec(domain, task)
        tags = ",".join(spec.tags)
        print(f"{spec.full_name:<26} agent={spec.agent:<8} tags={tags:<18} {spec.description}")
    return 0
