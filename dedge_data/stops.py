"""Stopping a command on SIGINT or SIGTERM: within seconds, cleanly, with one line.

Why not Python's own KeyboardInterrupt: it is raised wherever the main thread happens to be,
finalizers included (h5py's weakref callbacks during garbage collection), where Python prints
"Exception ignored in ..." and drops it, so a run went on to exit 0; and SIGTERM ran no cleanup
at all, leaving the partial shard and the lock. While :func:`handling` is active both signals
raise :class:`Stopped`; the signal is also recorded, so a raise lost in a finalizer (whose
report is silenced) is raised again by the next :func:`check`, which the long loops call
between samples, shards and transferred blocks. ``finally`` blocks then remove what the run
was writing, and the ``dedge`` group prints the one line and exits 128 + the signal number.

A second signal while the first is being handled ends the process at once: what it leaves
(a partial shard, a temporary file) is removed by the next run. A process forked from the one
that handles signals (a pool worker) ignores SIGINT, which a terminal sends to every process of
the group (the parent stops the pool), and dies at once on SIGTERM.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)
RESUME_HINT = "rerun the same command to resume"

_received: int | None = None   # the signal that asked this process to stop
_owner_pid: int | None = None  # the process whose handlers are installed (not its forks)
_deferred = 0                  # depth of deferred() blocks: a stop waits for their end


class Stopped(BaseException):
    """A signal asked the command to stop. A BaseException, as KeyboardInterrupt is, so that no
    ``except Exception`` takes it for an error; ``complete`` says what the command finished,
    ``hint`` how to go on."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum
        self.complete: str | None = None
        self.hint = RESUME_HINT   # how to go on; a command whose rerun does not resume says its own

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        """128 + the signal number, as a shell reports a process the signal ended."""
        return 128 + self.signum

    def __str__(self) -> str:
        done = f": {self.complete}" if self.complete else ""
        return f"Stopped by {self.name}{done}; {self.hint}"


def _on_signal(signum: int, frame: Any) -> None:
    global _received
    if os.getpid() != _owner_pid:   # a forked worker before its initializer ran
        _act_as_worker(signum)
        return
    if _received is not None:
        os.write(2, f"Stopped by {signal.Signals(signum).name} again: exiting at once; "
                    f"{RESUME_HINT}\n".encode())
        os._exit(128 + signum)
    _received = signum
    if _deferred == 0:
        raise Stopped(signum)


def _act_as_worker(signum: int) -> None:
    if signum == signal.SIGTERM:
        signal.signal(signum, signal.SIG_DFL)
        os.kill(os.getpid(), signum)


def _silence_lost_stops(unraisable: Any) -> None:
    """sys.unraisablehook: a Stopped raised inside a finalizer is not an error to print; the
    recorded signal makes the next check() raise it where it can propagate."""
    if not isinstance(unraisable.exc_value, Stopped):
        sys.__unraisablehook__(unraisable)


@contextmanager
def handling() -> Iterator[None]:
    """Turn SIGINT and SIGTERM into Stopped for the block (in the main thread only: elsewhere
    signals cannot be handled, and the block runs as it would without this)."""
    global _received, _owner_pid
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.getsignal(signum) for signum in SIGNALS}
    previous_hook = sys.unraisablehook
    _received, _owner_pid = None, os.getpid()
    for signum in SIGNALS:
        if previous[signum] is not signal.SIG_IGN:   # ignored by whoever started us (nohup, `cmd &`): stay so
            signal.signal(signum, _on_signal)
    sys.unraisablehook = _silence_lost_stops
    try:
        yield
        check()   # a stop whose raise was lost after the last check: the exit code still says so
    except Stopped:
        raise
    except BaseException as err:
        if _received is None:
            raise
        raise Stopped(_received) from err   # e.g. the pool broken by the same SIGTERM
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        sys.unraisablehook = previous_hook
        _received, _owner_pid = None, None


def check() -> None:
    """Raise Stopped if a signal asked to stop: call it where stopping is safe (between
    samples, shards, blocks). Only the main thread stops: in another thread (fsspec's event
    loop calling a progress callback) this does nothing."""
    if (_received is not None and os.getpid() == _owner_pid and _deferred == 0
            and threading.current_thread() is threading.main_thread()):
        raise Stopped(_received)


@contextmanager
def deferred() -> Iterator[None]:
    """A block a signal must not cut in two (taking a lock and recording its holder): a stop
    asked for inside it is raised when it ends."""
    global _deferred
    _deferred += 1
    try:
        yield
    finally:
        _deferred -= 1
    check()


@contextmanager
def completion(describe: Callable[[], str]) -> Iterator[None]:
    """Say what is complete when a stop passes through the block: ``describe()`` (e.g. "3 of 8
    shards complete in OUT") becomes the Stopped's ``complete``, unless an inner block said."""
    try:
        yield
    except Stopped as stop:
        if stop.complete is None:
            stop.complete = describe()
        raise


def as_worker() -> None:
    """In a pool worker: ignore SIGINT (the parent stops the pool) and die at once on SIGTERM,
    never printing a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


__all__ = ["RESUME_HINT", "Stopped", "as_worker", "check", "completion", "deferred", "handling"]
