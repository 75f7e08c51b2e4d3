"""The ``dedge`` program (setup.cfg's console script): the command line, with Ctrl-C covered from
the first instant.

Importing the command line takes a moment (click, numpy, the command modules), and until
``dedge_data.stops`` takes over, a Ctrl-C there printed Python's ``KeyboardInterrupt`` traceback
and SIGTERM ended the process without a word. This module imports nothing heavy: it first makes
either signal end the program with one line and exit 130 / 143 (nothing has been done yet), then
imports the command line, puts the handlers back and runs it: click turns a Ctrl-C while it parses
the arguments into "Aborted!", and the group installs the full stop handling for the command.
"""

from __future__ import annotations

import os
import signal
from typing import Any

START_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _stopped_while_starting(signum: int, frame: Any) -> None:
    os.write(2, f"Stopped by {signal.Signals(signum).name} while starting: nothing was done\n".encode())
    os._exit(128 + signum)


def guard_start() -> dict[int, Any]:
    """Make SIGINT / SIGTERM end the program quietly while it starts (a signal ignored by whoever
    started it, as ``nohup`` does, stays ignored); returns the handlers to put back."""
    previous = {signum: signal.getsignal(signum) for signum in START_SIGNALS}
    for signum, handler in previous.items():
        if handler is not signal.SIG_IGN:
            signal.signal(signum, _stopped_while_starting)
    return previous


def run() -> None:
    """Run the ``dedge`` command line."""
    previous = guard_start()
    from dedge_data.cli import main
    for signum, handler in previous.items():   # from here click and dedge_data.stops take over
        signal.signal(signum, handler)
    main(prog_name="dedge")
