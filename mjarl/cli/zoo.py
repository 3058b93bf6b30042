"""`mjarl zoo`: the yardstick followers, one line each."""

from __future__ import annotations

import argparse

from mjarl.cli import common


def register(subparsers: common.Subparsers) -> None:
    p = subparsers.add_parser("zoo", help="list the yardstick followers (weaknesses in docs/zoo.md)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mjarl.agents import zoo

    for name, text in zoo.describe():
        print(f"{name:<20} {text}")
    return 0
