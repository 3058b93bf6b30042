"""`mjarl minimize`: the mildest lead that still crashes a case's follower, at fault, written as a case."""

from __future__ import annotations

import argparse
from pathlib import Path

from mjarl.cli import common
from mjarl.errors import MjarlError


def register(subparsers: common.Subparsers) -> None:
    p = subparsers.add_parser(
        "minimize", help="the mildest lead that still crashes a case's follower, at fault, as a case",
        description="From a case, search for the least aggressive lead (by --objective) that still "
        "collides with the same follower, at the same friction and start, with the follower at "
        "fault under RSS, within the task's limits; write it as a new case (it replays bit for bit "
        "and names its origin) with a plot of both leads. Exit status: 0 a milder case written, 1 "
        "nothing milder found within the budget, 2 bad input.")
    p.add_argument("case", metavar="CASE", help="a case file")
    p.add_argument("--out", metavar="PATH.json", help="the minimized case (default: beside CASE, "
                   "CASE.min-OBJECTIVE.json; the plot beside it as .png)")
    common.add_minimize_options(p)
    p.add_argument("--follower", help="the case's own follower under another name (a moved file, a follower given "
                   "as module:factory); another follower is refused")
    common.add_trust_follower(p, "the case names")
    common.add_json(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    common.trust_named(args.follower)
    entry = minimize_one(args.case, args.out, args)
    args.result = {"command": "minimize", **entry}
    return 0 if entry["minimized"] else 1


def minimize_one(path: str | Path, out: str | Path | None, args: argparse.Namespace) -> dict:
    """`mjarl minimize` of one case: print the figures, write the case and its plot; its JSON entry."""
    from mjarl.testing import minimize
    from mjarl.testing.cases import Case

    if out is not None and Path(out).suffix != ".json":
        raise MjarlError(f"--out {str(out)!r}: the minimized case is written as a .json file")
    case = Case.load(Path(path))
    try:
        result = minimize.minimize(case, args.objective, args.budget, follower=getattr(args, "follower", None),
                                   trust=args.trust_follower, origin_path=Path(path).resolve())
    except MjarlError as exc:
        raise MjarlError(f"{path}: {exc}") from None
    entry = {"path": str(path), "objective": args.objective, "simulations": result.simulations,
             "before": result.before, "after": result.after, "minimized": None, "plot": None}
    print(f"{path}: {result.summary()}")
    if result.case is not None:
        written, png = minimize.write(result, out or minimize.default_out(path, args.objective))
        entry.update(minimized=str(written), plot=str(png))
        print(f"minimized case: {written} (plot {png})")
    return entry
