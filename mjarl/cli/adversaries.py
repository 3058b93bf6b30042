"""`mjarl adversaries`: the attack methods, one line each."""

from __future__ import annotations

import argparse

from mjarl.cli import common


def register(subparsers: common.Subparsers) -> None:
    p = subparsers.add_parser("adversaries", help="list the attack methods, one line each")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for name, text in common.method_descriptions().items():
        print(f"{name:<10} {text}")
    return 0
