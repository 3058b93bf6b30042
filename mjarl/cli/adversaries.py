"""`mjarl adversaries`: the attack methods, one line each."""

from __future__ import annotations

import argparse

from mjarl.cli import common


def register(subparsers: common.Subparsers) -> None:
    p = subparsers.add_parser("adversaries", help="list the attack methods, one line each")
    p.add_argument("--settings", action="store_true",
                   help="also list each method's settings (--method-set METHOD.FIELD=VALUE) with their defaults")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for name, text in common.method_descriptions().items():
        print(f"{name:<10} {text}")
        if args.settings:
            for field, default, doc in common.method_settings(name):
                print(f"  {name}.{field}={_shown(default)}" + (f"  {_first_sentence(doc)}" if doc else ""))
    return 0


def _shown(value: object) -> str:
    """A default as --method-set takes it (a tuple as comma-separated items)."""
    if isinstance(value, (tuple, list)):
        return ",".join(str(v) for v in value)
    return str(value)


def _first_sentence(doc: str) -> str:
    head, dot, _ = doc.partition(". ")
    return head + "." if dot else doc
