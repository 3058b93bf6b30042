"""`mjarl drive-test`: the paper's scripted driving test (Table IV) of a follower."""

from __future__ import annotations

import argparse

from mjarl.cli import common, options


def register(subparsers: common.Subparsers) -> None:
    from mjarl.testing import drive_test

    p = subparsers.add_parser("drive-test", help="the paper's scripted driving test (Table IV) of a follower")
    p.add_argument("follower", metavar="FOLLOWER",
                   help="reference, a TorchScript file (*.pt) or package.module:factory")
    p.add_argument("--hours", type=float, default=10.0, help="simulated hours in total (default: the paper's 10)")
    p.add_argument("--seed", type=int, default=options.default_arg(drive_test.run, "seed"),
                   help="seed of the frictions, starts and lead scripts")
    worlds = options.default_arg(drive_test.run, "worlds")
    p.add_argument("--worlds", type=int, default=worlds, help=f"worlds stepped together (default: {worlds})")
    common.add_physics(p)
    common.add_quiet(p)
    common.add_json(p)
    common.add_yes(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from mjarl.testing import drive_test

    common.positive(args.hours, "--hours")
    options.confirm_duration(args.hours, args.yes, f"--hours {args.hours:g}")
    common.trust_named(args.follower)
    result = drive_test.run(args.follower, args.hours, seed=args.seed, worlds=args.worlds,
                            progress=not args.quiet, physics=args.physics)
    args.result = {"command": "drive-test", **dataclasses.asdict(result)}
    print(result.table())
    return 0
