"""Child processes that receive signals as a terminal's foreground job would.

A test runner started in the background (``cmd &`` in a script) inherits SIGINT ignored, and its
children inherit that too; dedge then keeps ignoring SIGINT, as any well-behaved tool does. The
tests that send SIGINT start their children with the default handler restored, so they test
what a user at a terminal gets whatever started the suite.
"""

from __future__ import annotations

import signal


def as_foreground_job() -> None:
    """A ``preexec_fn``: SIGINT and SIGTERM back to their defaults in the child."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
