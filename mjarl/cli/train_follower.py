"""`mjarl train-follower`: train the IL or RL follower by the shipped weights' recipe (resumable)."""

from __future__ import annotations

import argparse
import signal

from mjarl.cli import common
from mjarl.errors import MjarlError


def register(subparsers: common.Subparsers) -> None:
    p = subparsers.add_parser("train-follower", help="train the IL or RL follower (the shipped weights' recipe)")
    p.add_argument("kind", choices=["il", "rl"], help="imitation learning (il) or reinforcement learning (rl)")
    p.add_argument("--seed", type=int, default=0, help="seed of the data and the initial weights (default: 0)")
    p.add_argument("--out", required=True, help="output folder; rerunning with it resumes")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a recipe field (JSON value), e.g. --set epochs=5; repeatable")
    common.add_quiet(p, "bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.kind == "il":
        from mjarl.learn.train_il import ILConfig as Config
        from mjarl.learn.train_il import train
    else:
        from mjarl.learn.train_rl import RLConfig as Config
        from mjarl.learn.train_rl import train
    config = Config(seed=args.seed, **overrides(Config, args.set or []))
    from mjarl.testing.attack import RunInterrupted

    # Training checkpoints atomically as it goes, so a signal may stop it anywhere: the folder resumes from
    # its last checkpoint. SIGTERM is made to stop it as Ctrl-C does.
    received: list[int] = []

    def interrupt(signum: int, frame: object) -> None:
        received.append(signum)
        raise KeyboardInterrupt

    previous = {s: signal.signal(s, interrupt) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        card = train(config, args.out, progress=not args.quiet)
    except KeyboardInterrupt:
        raise RunInterrupted(received[-1] if received else signal.SIGINT,
                             "the folder keeps its last checkpoint") from None
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    print(f"wrote {args.out}/{card['weights_file']} sha256 {card['sha256']}")
    return 0


def overrides(config: type, items: list[str]) -> dict:
    """{field: value} of the --set KEY=VALUE items (values in JSON) for the recipe dataclass `config`."""
    import dataclasses
    import json

    values = {}
    fields = {f.name: f.type for f in dataclasses.fields(config)}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise MjarlError(f"--set takes KEY=VALUE with KEY one of {sorted(fields)}, got {item!r}")
        try:
            values[key] = json.loads(value)
        except json.JSONDecodeError:
            raise MjarlError(f"--set {key}= takes a JSON value (e.g. 5, 0.1, true), got {value!r}") from None
    return values
