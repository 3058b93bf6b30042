"""`mjarl bench`: control steps/s of each layer of the closed loop (`mjarl.experiments.bench`)."""

from __future__ import annotations

import argparse

from mjarl.cli import common, options


def register(subparsers: common.Subparsers) -> None:
    from mjarl.experiments import bench

    p = subparsers.add_parser("bench", help="control steps/s of each layer of the closed loop, as ratios to physics")
    p.add_argument("--worlds", type=int, nargs="+", default=options.default_arg(bench.table, "worlds"),
                   help="batch sizes to measure, one row each")
    p.add_argument("--seconds", type=float, default=options.default_arg(bench.table, "seconds"),
                   help="measuring time per cell")
    p.add_argument("--threads", type=int, default=options.default_arg(bench.table, "nthread"), help="Batch threads")
    p.add_argument("--grid", action="store_true",
                   help="the grid's workload instead (paper runs of 16 worlds): episodes per core-hour alone vs "
                        "packed, measuring for 10x --seconds")
    p.add_argument("--learners", type=int, default=options.default_arg(bench.grid, "learners"),
                   help="runs in the --grid workload (and in its pack)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mjarl.experiments import bench

    lines = (bench.grid(args.learners, seconds=args.seconds * 10) if args.grid
             else bench.table(tuple(args.worlds), args.seconds, args.threads))
    for line in lines:
        print(line, flush=True)
    return 0
