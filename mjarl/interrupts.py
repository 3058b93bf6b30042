"""SIGINT and SIGTERM from the first instruction of `import mjarl` on: never a traceback, never lost.

`import mjarl` takes about two seconds (MuJoCo, torch). A Ctrl-C in that time used to give a traceback
from deep inside an import, or be swallowed by one, after which the command ran to the end with status 0.
So the package records the two signals while it imports (`hold`, the first thing `mjarl/__init__.py`
does), where their handlers are still Python's defaults:

- imported as a library (`release`, the last thing the package does): the defaults come back and a signal
  that came meanwhile is delivered again, so `import mjarl` raises KeyboardInterrupt (or ends on SIGTERM)
  as it would have, only once the import is whole;
- as the `mjarl` command (`python -m mjarl` or the console script): the recording stays until
  `mjarl.cli.main` calls `start_cli`, which reports a signal already received (the command then exits
  128 + its number with one line, before it does anything) and from then on turns each signal into
  `Interrupted` (a KeyboardInterrupt) that main turns into that one line. A signal that some library code
  swallowed is still on record (`received`), and main does not exit 0 after it.

Commands that stop cleanly on a signal (`mjarl.testing.attack.StopSignals`) install their own handlers
over these for as long as they run.
"""

from __future__ import annotations

import contextlib
import signal
import sys
from collections.abc import Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_DEFAULTS = {signal.SIGINT: signal.default_int_handler, signal.SIGTERM: signal.SIG_DFL}

_received: list[int] = []  # signals recorded or raised, oldest first
_held: dict = {}  # signal -> handler replaced by `hold`


class Interrupted(KeyboardInterrupt):
    """A signal (`signum`) that stops the `mjarl` command; a KeyboardInterrupt, so that code which cleans
    up after Ctrl-C does so for SIGTERM too."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _record(signum: int, frame: object) -> None:
    _received.append(signum)


def _raise(signum: int, frame: object) -> None:
    _received.append(signum)
    if _in_swallowing_callback(frame):
        # An exception raised here would be printed as "Exception ignored in ..." and lost: deliver the signal
        # again once the callback (a few bytecodes) has returned.
        _redeliver_soon(signum)
        return
    raise Interrupted(signum)


def _in_swallowing_callback(frame: object) -> bool:
    """Whether `frame` is importlib's module-lock weakref callback, where Python ignores exceptions (a
    signal lands there when it comes while a lazy import releases its lock)."""
    code = getattr(frame, "f_code", None)
    return code is not None and code.co_name == "cb" and code.co_filename.startswith("<frozen importlib")


def _redeliver_soon(signum: int, delay_s: float = 0.01) -> None:
    import threading

    _received.remove(signum)  # it is recorded again when it comes back
    timer = threading.Timer(delay_s, signal.raise_signal, (signum,))
    timer.daemon = True
    timer.start()


def _main_thread() -> bool:
    import threading  # here, not at the top: `hold` runs before anything but `signal` is imported

    return threading.current_thread() is threading.main_thread()


def is_cli() -> bool:
    """Whether this process is the `mjarl` command: the console script, or `python -m mjarl`."""
    import os

    if sys.argv and os.path.basename(sys.argv[0]) in ("mjarl", "mjarl.exe"):
        return True
    orig = list(getattr(sys, "orig_argv", []))
    return any(a == "-m" and b == "mjarl" for a, b in zip(orig, orig[1:], strict=False))


def hold(early: list[int] | None = None, early_handler: object = None) -> None:
    """Record SIGINT and SIGTERM instead of acting on them, where their handlers are still the defaults
    (a handler of the user's own is left alone) and this is the main thread (elsewhere `signal.signal`
    raises ValueError). `early_handler`: the bare recorder `mjarl/__init__.py` installs before importing
    this module, which counts as the default and is replaced; `early`: the signals it caught."""
    for sig in SIGNALS:
        current = signal.getsignal(sig)
        if current is _DEFAULTS[sig] or (early_handler is not None and current is early_handler):
            try:
                signal.signal(sig, _record)
            except ValueError:  # not the main thread: signals are the main thread's to handle
                return
            _held[sig] = _DEFAULTS[sig]
    _received.extend(early or ())  # after the handlers changed hands, so none falls between them


def release() -> None:
    """Give back the handlers `hold` replaced, and deliver again a signal that came meanwhile."""
    if not _held:
        return
    for sig, handler in _held.items():
        if signal.getsignal(sig) is _record:
            signal.signal(sig, handler)
    _held.clear()
    if _received:
        signum = _received[0]
        _received.clear()
        signal.raise_signal(signum)


def release_unless_cli() -> None:
    """The end of `import mjarl`: `release`, unless this process is the `mjarl` command (then `start_cli`
    takes the recorded signals over)."""
    if not is_cli():
        release()


def received() -> int | None:
    """The first signal recorded or raised since `import mjarl` (None if none came)."""
    return _received[0] if _received else None


@contextlib.contextmanager
def start_cli() -> Iterator[int | None]:
    """For `mjarl.cli.main`: yields the signal already received (None if none came); within the block a
    SIGINT or SIGTERM raises `Interrupted`. The handlers before it come back at its end (main is also
    called in-process, by tests)."""
    if not _main_thread():
        yield received()
        return
    _held.clear()  # the command takes over from `hold`
    previous = {sig: signal.signal(sig, _raise) for sig in SIGNALS}
    try:
        yield received()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, _DEFAULTS[sig] if handler is _record else handler)
        _received.clear()
