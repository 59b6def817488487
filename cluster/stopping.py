"""A graceful stop for long runs: SIGTERM (or Ctrl-C) ends training at the next iteration boundary.

Why: a run killed mid-iteration loses everything since its last checkpoint and never exports its
policy. With this, the loop leaves as it does at ``--max-minutes``: final checkpoint, policy, report.
A second signal stops at once (KeyboardInterrupt). SIGINT is left alone where it is ignored, as in
background jobs started by a non-interactive shell.
"""

from __future__ import annotations

import signal
import sys
import threading


class StopRequest:
    """Context manager; ``requested`` turns True at the first SIGTERM/SIGINT while it is active."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, object] = {}

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():  # signals reach the main thread only
            for sig in (signal.SIGTERM, signal.SIGINT):
                if signal.getsignal(sig) is not signal.SIG_IGN:
                    self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        name = signal.Signals(signum).name
        print(
            f"{name}: stopping after this iteration (checkpoint and export); again to stop now",
            file=sys.stderr,
        )

    def __exit__(self, *exc) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        self._previous.clear()
