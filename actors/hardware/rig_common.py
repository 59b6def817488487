"""The operator's side of a simulated rig, which every rig has alike.

`RigProcesses` owns what an operator holds while a rig runs: the hub, its own session and inboxes, the
MCAP recorder and the node processes, started together and closed in the reverse order whatever happened.
(The key conventions the rigs share are `cluster.bus.RigKeys` and `SafeRigKeys`.)
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path

from dexray.actors.hardware.node_process import NodeProcess, start_together, stop_all
from dexray.cluster.bus import Hub, Inbox, open_session
from dexray.cluster.codecs import Codec
from dexray.cluster.errors import UserError
from dexray.cluster.recorder import McapRecorder


def record_path(record: str | Path | None) -> Path | None:
    """The MCAP file to write (None: no recording); a directory is refused before anything starts."""
    path = Path(record) if record is not None else None
    if path is not None and path.is_dir():
        raise UserError(f"record path {path} is a directory; give a file name such as rig.mcap")
    return path


class RigProcesses(ABC):
    """The operator's side of a rig: ``with Rig(...) as rig:`` starts hub, session, recorder and nodes.

    A subclass's ``start`` prepares what its nodes need, then calls `_launch`, which opens the bus, calls
    ``_connect(session)`` (the operator's inboxes via `_inbox`, and its outboxes) and ``_make_nodes``, and
    starts the nodes together. ``close`` (also on a failed start) stops them and keeps their statistics
    in ``node_stats``; the recording is kept unless the run ended in an error that is not a UserError.
    """

    recorder_settle_s = 0.1  # wall time for the last messages in flight to reach the recorder

    def __init__(self, record: str | Path | None):
        self.record = record_path(record)
        self._hub = self._session = self._recorder = None
        self._inboxes: list[Inbox] = []
        self._nodes: list[NodeProcess] = []
        self.node_stats: dict = {}
        self.recorder_stats: dict | None = None

    def __enter__(self):
        return self.start()

    def __exit__(self, exc_type, *_exc) -> None:
        self.close(keep_recording=exc_type is None or issubclass(exc_type, UserError))

    @abstractmethod
    def start(self):
        """Prepare the nodes' configuration, `_launch`, return self."""

    @abstractmethod
    def _connect(self, session) -> None:
        """Declare the operator's inboxes (`_inbox`) and outboxes on ``session``."""

    @abstractmethod
    def _make_nodes(self, endpoint: str) -> list[NodeProcess]:
        """The rig's node processes (not started yet), each a client of the hub at ``endpoint``."""

    def _inbox(self, codec: Codec, on_message: Callable, key_expr: str) -> Inbox:
        """An operator inbox on ``key_expr``, closed with the session."""
        inbox = Inbox(codec, on_message).subscribe(self._session, key_expr)
        self._inboxes.append(inbox)
        return inbox

    def _launch(self, rig: str, ready_timeout_s: float) -> None:
        """Open the bus and start the nodes together; a failure closes whatever was opened and re-raises."""
        self._hub = Hub().start()
        try:
            self._session = open_session(self._hub.endpoint)
            self._cond = threading.Condition()  # the callbacks notify the operator's waits
            self._connect(self._session)
            if self.record is not None:
                self._recorder = McapRecorder(self._session, rig, self.record)
            self._nodes = self._make_nodes(self._hub.endpoint)
            start_together(self._nodes, ready_timeout_s)
        except BaseException:
            self.close(keep_recording=False)
            raise

    def close(self, keep_recording: bool = True) -> dict:
        self.node_stats = stop_all(self._nodes)
        self._nodes = []
        if self._recorder is not None:
            time.sleep(self.recorder_settle_s)
            self.recorder_stats = self._recorder.stats()
            self._recorder.close(keep=keep_recording)
            self._recorder = None
        if self._session is not None:
            for inbox in self._inboxes:
                inbox.close()
            self._inboxes = []
            self._session.close()
            self._session = None
        if self._hub is not None:
            self._hub.close()
            self._hub = None
        return self.node_stats
