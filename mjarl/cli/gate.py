"""`mjarl gate`: a CI gate; replay a case corpus against a follower, attack it for a budget."""

from __future__ import annotations

import argparse
from pathlib import Path

from mjarl.cli import common, options
from mjarl.errors import MjarlError


def register(subparsers: common.Subparsers) -> None:
    from mjarl.testing.gate import GateConfig

    p = subparsers.add_parser(
        "gate", help="a CI gate: replay a case corpus against a follower, attack it for a budget; exit 1 on any "
        "collision", description="Replay every case of --cases against FOLLOWER (a collision fails the case), then "
        "attack it for --episodes (any collision fails the attack). Exit status: 0 nothing collided, 1 something "
        "did, 2 bad input. --junit writes JUnit XML: one testcase per case and one for the attack.")
    p.add_argument("follower", metavar="FOLLOWER", help="the follower under test (as attack's --follower)")
    p.add_argument("--cases", nargs="+", metavar="PATH",
                   help="case files, or folders of them (*.json, searched recursively)")
    options.add(p, GateConfig, "episodes")
    common.add_adversary(p, GateConfig)
    common.add_lead_speed(p, GateConfig)
    options.add(p, GateConfig, "worlds")
    common.add_episode_seconds(p, GateConfig)
    common.add_friction(p, GateConfig)
    options.add(p, GateConfig, "seed")
    p.add_argument("--junit", metavar="PATH.xml", help="write JUnit XML for the CI system")
    p.add_argument("--out", metavar="DIR", help="keep the attack's run folder (its cases) here; default: a "
                   "temporary folder, removed")
    common.add_trust_follower(p)
    common.add_quiet(p)
    common.add_json(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mjarl import files
    from mjarl.testing.attack import StopSignals
    from mjarl.testing.gate import GateConfig, run_gate

    config = options.config_from(GateConfig, args, cases=tuple(args.cases or ()))
    if args.junit and not Path(args.junit).resolve().parent.is_dir():
        raise MjarlError(f"--junit {args.junit}: its folder does not exist")
    common.trust_named(args.follower)
    with StopSignals() as stop:
        result = run_gate(config, out=args.out, trust=args.trust_follower, progress=not args.quiet, should_stop=stop)
    for check in result.checks:
        print(f"{'FAIL' if check.failure else 'ok  '} {check.name}" + (f": {check.failure}" if check.failure else ""))
    attack = next((c.data for c in result.checks if c.classname.endswith("attack")), None)
    lowest = (f"; attack's lowest min t_h {attack['lowest_min_headway_s']:.3f} s (episode "
              f"{attack['lowest_min_headway_episode']})" if attack and attack["lowest_min_headway_s"] is not None
              else "")
    print(f"gate {args.follower}: {'passed' if result.passed else 'FAILED'}, {result.failures} of "
          f"{len(result.checks)} checks collided{lowest}")
    if args.junit:
        print(f"junit: {files.atomic_write_text(Path(args.junit), result.junit_xml())}")
    args.result = {"command": "gate", **result.as_dict(), "junit": args.junit}
    return 0 if result.passed else 1
