"""How `mjarl.cli.main` runs a command: its exit status, the one line of an error, the JSON mode, and a
signal at any moment (`mjarl.interrupts`)."""

from __future__ import annotations

import argparse
import errno
import json
import os
import shlex
import signal
import sys
from collections.abc import Callable

from mjarl import interrupts
from mjarl.errors import MjarlError

RESUMABLE = ("attack", "campaign", "power", "train-follower")
"""Commands whose folder resumes when the same command is run again."""


def main(argv: list[str], build_parser: Callable[[], argparse.ArgumentParser]) -> int:
    """`mjarl.cli.main` on `argv` (the arguments after the program's name), with the parser
    `build_parser` makes."""
    command = next((a for a in argv if not a.startswith("-")), "")
    with interrupts.start_cli() as early:
        if early is not None:  # came while mjarl imported: nothing has started
            return stopped(command, early, argv)
        try:
            status = run(argv, build_parser())
        except KeyboardInterrupt as exc:
            return stopped(command, getattr(exc, "signum", None) or interrupts.received() or signal.SIGINT, argv)
        except BrokenPipeError:  # `mjarl ... | head`: the reader has what it wanted; no traceback
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # Python's own flush at exit
            return 128 + signal.SIGPIPE
        late = interrupts.received()
        if late is not None and status == 0:  # a signal that some library code swallowed
            return stopped(command, late, argv)
        return status


def stopped(command: str, signum: int, argv: list[str]) -> int:
    """One line for a command a signal stopped (outside a clean stop of its own); 128 + the signal."""
    name = signal.Signals(signum).name
    again = f"; rerun to resume: {shlex.join(['mjarl', *argv])}" if command in RESUMABLE else ""
    print(f"mjarl{' ' + command if command else ''}: stopped by {name}{again}", file=sys.stderr, flush=True)
    return 128 + signum


def run(argv: list[str], parser: argparse.ArgumentParser) -> int:
    """`main` within its signal handling: the command's own exit status, or the one line of an error."""
    args = parser.parse_args(argv)
    args.argv = list(argv)  # for a command that records how it was run (`mjarl power`)
    from mjarl.testing.attack import WRITE_ERRNOS, RunInterrupted

    again = shlex.join(["mjarl", *argv])
    try:
        if getattr(args, "json", False):
            return as_json(args)
        return args.func(args)
    except MjarlError as exc:  # bad input: one line; anything else is a bug and keeps its traceback
        exc = MjarlError(str(exc) + foreign_flags(parser, args.command, str(exc)))
        print(f"mjarl {args.command}: error: {exc}", file=sys.stderr)
        if getattr(args, "json", False):
            print(json.dumps({"command": args.command, "exit_status": 2, "error": str(exc)}))
        return 2
    except RunInterrupted as exc:
        name = signal.Signals(exc.signum).name
        print(f"mjarl {args.command}: stopped by {name} ({exc}); resume with: {again}", file=sys.stderr)
        return 128 + exc.signum
    except OSError as exc:
        if exc.errno not in WRITE_ERRNOS:
            raise
        fix = "free space" if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG) else "fix that"
        hint = f"; the folder resumes: {fix}, then rerun {again}" if args.command in RESUMABLE else ""
        print(f"mjarl {args.command}: error: cannot write {exc.filename or 'a file'}: {exc.strerror}{hint}",
              file=sys.stderr)
        return 1


def as_json(args: argparse.Namespace) -> int:
    """Run a command with --json: everything it prints goes to stderr, and stdout gets one JSON object,
    the command's `args.result` with its "exit_status" (README: "Machine-readable output")."""
    import contextlib

    with contextlib.redirect_stdout(sys.stderr):
        status = args.func(args)
    print(json.dumps(finite({**getattr(args, "result", {"command": args.command}), "exit_status": status})),
          flush=True)
    return status


def finite(value: object) -> object:
    """`value` with every inf and NaN float, at any depth, as None (JSON has neither: null stands for them)."""
    import math

    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


def flags_of(parser: argparse.ArgumentParser) -> dict[str, set[str]]:
    """{subcommand: its option strings} of the `mjarl` parser."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {name: {s for a in p._actions for s in a.option_strings} for name, p in sub.choices.items()}


def foreign_flags(parser: argparse.ArgumentParser, command: str, message: str) -> str:
    """Where an error from library code (shared by several commands) names a flag `command` does not have,
    what to say instead: which commands have it. "" where every flag it names is `command`'s."""
    import re

    flags = flags_of(parser)
    missing = [f for f in dict.fromkeys(re.findall(r"(?<![\w-])--[a-z][a-z-]*", message))
               if f not in flags.get(command, set())]
    notes = []
    for flag in missing:
        owners = sorted(name for name, options in flags.items() if flag in options)
        where = f"a flag of {', '.join('mjarl ' + o for o in owners)}" if owners else "not a flag of mjarl"
        notes.append(f"{flag} is {where}, not of mjarl {command}")
    return f" ({'; '.join(notes)})" if notes else ""
