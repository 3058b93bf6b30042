"""`mjarl trust`: add follower files to your trust list, or show it."""

from __future__ import annotations

import argparse
from pathlib import Path

from mjarl.cli import common
from mjarl.errors import MjarlError


def register(subparsers: common.Subparsers) -> None:
    p = subparsers.add_parser("trust", help="trust follower files, so that cases and configs naming them may run "
                              "them", description="Add follower files' SHA-256s to your trust list "
                              "(MJARL_TRUST_FILE, else $XDG_CONFIG_HOME/mjarl/trusted.json): a follower file a case "
                              "or config names runs only if you trusted it. Naming a file with --follower trusts it "
                              "too.")
    p.add_argument("files", nargs="*", metavar="FILE", help="follower files to trust")
    p.add_argument("--list", action="store_true", help="show the trusted SHA-256s and where they were named")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mjarl.agents import trust

    if args.list:
        for digest, entry in sorted(trust.trusted().items(), key=lambda item: str(item[1].get("path"))):
            print(f"{digest}  {entry.get('path', '')}")
        print(f"({len(trust.trusted())} trusted follower files in {trust.trust_file()})")
        return 0
    if not args.files:
        raise MjarlError("name the follower files to trust (mjarl trust FILE ...), or --list")
    for f in args.files:
        print(f"trusted {trust.add(f)}  {Path(f).resolve()}")
    return 0
