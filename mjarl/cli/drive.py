"""`mjarl drive`: one episode of a follower behind a task's scripted lead (`mjarl.experiments.drive`)."""

from __future__ import annotations

import argparse

from mjarl.cli import common


def register(subparsers: common.Subparsers) -> None:
    p = subparsers.add_parser("drive", help="one episode of a follower (default: the reference) behind a "
                              "scripted lead")
    p.add_argument("task", metavar="DOMAIN/TASK", help="the task to drive (`mjarl tasks` lists them)")
    p.add_argument("--follower", metavar="NAME", default=None,
                   help="the follower: reference (default), il, rl, a zoo name, a TorchScript file (*.pt) or "
                        "package.module:factory")
    p.add_argument("--seconds", type=float, default=300.0, help="simulated seconds (default: 300)")
    p.add_argument("--seed", type=int, default=0, help="seed of friction, start and lead script")
    common.add_quiet(p)
    common.add_viewer_options(p, rerun="save a Rerun recording (or send it to a viewer URL)",
                              video="render an offscreen video (EGL)", plot="plot v, a and t_h of the episode")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mjarl.experiments import drive as episode

    common.check_viewer(args)
    common.trust_named(args.follower)
    summary, trace = episode.drive(args.task, args.seconds, args.seed, progress=not args.quiet,
                                   follower=args.follower)
    for key, value in summary.items():
        print(f"{key:<22} {value:.3f}" if isinstance(value, float) else f"{key:<22} {value}")
    collision_step = len(trace["time_s"]) - 1 if summary["collision"] else None
    common.visualise(args, trace, f"drive {summary['task']} seed {args.seed}", collision_step, None, None)
    return 0
