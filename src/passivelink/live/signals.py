"""Stopping a real-time loop cleanly on SIGINT/SIGTERM (the node and the proxy)."""

from __future__ import annotations

import signal


def stop_on_signals(loop) -> None:
    """SIGINT and SIGTERM set `loop.stop_reason` to the signal's name ("SIGINT", "SIGTERM").

    The handler only records the signal: the loop checks `stop_reason` between periods, so a
    period is never cut in half and what was recorded is still saved.
    """

    def handler(signum, frame):
        loop.stop_reason = signal.Signals(signum).name

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, handler)
