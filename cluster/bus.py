"""The Zenoh bus: loopback-only sessions, the key scheme, typed publishers and a tolerant subscriber.

Topology: one *hub* session (Zenoh router mode) listens on ``tcp/127.0.0.1:<port>``; every node
opens a *client* session that connects to that endpoint explicitly. Multicast and gossip scouting are
off, so nothing is discovered or announced on the network and nodes never listen themselves. The
hub runs in its own process (:class:`Hub`) so that no Python callback (and no GIL) sits on the
routing path between plant and controller.
"""

from __future__ import annotations

import ipaddress
import json
import multiprocessing as mp
import re
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import zenoh

from dexray.cluster.codecs import Codec, MalformedMessage
from dexray.cluster.errors import UserError

M = TypeVar("M")

KEY_ROOT = "dexray"
_PART = re.compile(r"^[A-Za-z0-9_\-]+$")


def key(rig: str, device: str, stream: str) -> str:
    """``dexray/<rig>/<device>/<stream>``; each part is letters, digits, '_' or '-' (no wildcards)."""
    for name, part in (("rig", rig), ("device", device), ("stream", stream)):
        if not isinstance(part, str) or not _PART.match(part):
            raise ValueError(f"bus key {name} {part!r} must be non-empty letters, digits, '_' or '-'")
    return f"{KEY_ROOT}/{rig}/{device}/{stream}"


def rig_keys(rig: str) -> str:
    """The key expression matching every stream of one rig: ``dexray/<rig>/**``."""
    key(rig, "x", "x")
    return f"{KEY_ROOT}/{rig}/**"


@dataclass(frozen=True)
class RigKeys:
    """Keys of one rig; several rigs can share a bus under different names (a subclass names the default)."""

    rig: str

    @property
    def all(self) -> str:
        return rig_keys(self.rig)


@dataclass(frozen=True)
class SafeRigKeys(RigKeys):
    """The streams of a rig whose safety node stands between controller and plant, at the same places on
    every such rig: the plant's commands, the safety status, the operator's control requests."""

    @property
    def command(self) -> str:  # the plant's commands, from the safety node
        return key(self.rig, "safety", "command")

    @property
    def safety_status(self) -> str:  # SafetyStatus
        return key(self.rig, "safety", "status")

    @property
    def control(self) -> str:  # RigControl, from the operator
        return key(self.rig, "operator", "control")


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (the OS picks it); the hub binds it right after."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def loopback_endpoint(port: int = 0) -> str:
    """``tcp/127.0.0.1:<port>``; port 0 picks a free one."""
    if not 0 <= port < 65536:
        raise UserError(f"bus port {port} is out of range 0..65535")
    return f"tcp/127.0.0.1:{port or free_port()}"


def _check_endpoint(endpoint: str, allow_remote: bool) -> None:
    m = re.match(r"^tcp/(\[[^\]]+\]|[^:/]+):(\d+)$", endpoint)
    if not m:
        raise UserError(f"bus endpoint {endpoint!r} is not of the form tcp/<host>:<port>")
    host = m.group(1).strip("[]")
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if not loopback and not allow_remote:
        raise UserError(f"bus endpoint {endpoint!r} is not on loopback; pass allow_remote=True to use it")


def session_config(endpoint: str, role: str, *, allow_remote: bool = False) -> zenoh.Config:
    """Config for the hub (router listening on ``endpoint``) or a node (client connecting to it)."""
    if role not in ("hub", "node"):
        raise ValueError(f"role must be 'hub' or 'node', not {role!r}")
    _check_endpoint(endpoint, allow_remote)
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps("router" if role == "hub" else "client"))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps([endpoint] if role == "hub" else []))
    cfg.insert_json5("connect/endpoints", json.dumps([] if role == "hub" else [endpoint]))
    return cfg


def open_session(endpoint: str, role: str = "node", *, allow_remote: bool = False) -> zenoh.Session:
    """Open a Zenoh session; an unreachable or unbindable endpoint is a :class:`UserError`."""
    try:
        return zenoh.open(session_config(endpoint, role, allow_remote=allow_remote))
    except zenoh.ZError as e:
        what = "listen on" if role == "hub" else "reach the Zenoh hub at"
        raise UserError(f"cannot {what} {endpoint}: {e}") from None


def _hub_main(endpoint: str, ready, stop, allow_remote: bool) -> None:
    try:
        session = open_session(endpoint, "hub", allow_remote=allow_remote)
    except UserError as e:
        ready.send(str(e))
        return
    ready.send("ok")
    stop.wait()
    session.close()


class Hub:
    """The bus's router in a child process; ``with Hub() as hub: open_session(hub.endpoint)``."""

    def __init__(self, endpoint: str | None = None, *, allow_remote: bool = False):
        self.endpoint = endpoint or loopback_endpoint(0)
        self._allow_remote = allow_remote
        self._proc = None
        self._stop = None

    def start(self, timeout_s: float = 20.0) -> Hub:
        _check_endpoint(self.endpoint, self._allow_remote)
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe(duplex=False)
        self._stop = ctx.Event()
        self._proc = ctx.Process(
            target=_hub_main, args=(self.endpoint, child, self._stop, self._allow_remote), daemon=True
        )
        self._proc.start()
        if not parent.poll(timeout_s):
            self.close()
            raise RuntimeError(f"bus hub at {self.endpoint} did not start within {timeout_s} s")
        answer = parent.recv()
        if answer != "ok":
            self.close()
            raise UserError(answer)
        return self

    def close(self) -> None:
        if self._proc is None:
            return
        self._stop.set()
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._proc = None

    def __enter__(self) -> Hub:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


class Outbox(Generic[M]):
    """A publisher of one message type that numbers messages (seq 0, 1, 2, ...) and stamps them."""

    def __init__(
        self,
        session: zenoh.Session,
        key_expr: str,
        codec: Codec[M],
        *,
        realtime: bool = False,
        block: bool = False,
    ) -> None:
        """``block``: wait instead of dropping when the link is congested (lockstep streams, where every
        message counts); the default drops, so a slow reader never stalls a real-time publisher."""
        self.codec = codec
        self.seq = 0
        self._pub = session.declare_publisher(
            key_expr,
            encoding=zenoh.Encoding(codec.bus_encoding),
            express=realtime,
            priority=zenoh.Priority.REAL_TIME if realtime else zenoh.Priority.DATA,
            congestion_control=zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP,
        )

    def publish(self, msg: M) -> M:
        """Publish ``msg`` with the next seq (and ``stamp_ns`` = now if it is 0); returns what was sent."""
        return self.send(**{k: v for k, v in vars(msg).items() if k != "seq"})

    def send(self, stamp_ns: int = 0, **fields: Any) -> M:
        """Build and publish a message from its fields; seq is the next one, ``stamp_ns`` 0 means now."""
        msg = self.codec.cls(seq=self.seq, stamp_ns=stamp_ns or time.time_ns(), **fields)
        self._pub.put(self.codec.encode(msg))
        self.seq += 1
        return msg

    def close(self) -> None:
        self._pub.undeclare()


class Inbox(Generic[M]):
    """Zenoh subscriber callback that decodes, keeps the newest message and never raises.

    Malformed payloads are counted and dropped; so are messages whose seq does not increase for their
    key (a replayed, duplicated or reordered message must never be applied). Gaps in seq are counted
    as ``lost``. ``on_message(msg, recv_ns)`` runs for each accepted message; its exceptions are
    counted as ``handler_errors`` (first one kept in ``first_error``) so the node loop keeps going.
    A restarted publisher numbers from 0 again, so it needs a fresh Inbox on the receiving side.
    """

    def __init__(self, codec: Codec[M], on_message: Callable[[M, int], None] | None = None) -> None:
        self.codec = codec
        self.on_message = on_message
        self.received = self.accepted = self.malformed = self.out_of_order = 0
        self.lost = self.handler_errors = 0
        self.first_error: str | None = None
        self._last_seq: dict[str, int] = {}
        self._latest: tuple[M, int] | None = None
        self._taken: tuple[M, int] | None = None
        self._lock = threading.Lock()
        self._sub = None

    def subscribe(self, session: zenoh.Session, key_expr: str) -> Inbox[M]:
        self._sub = session.declare_subscriber(key_expr, self)
        return self

    def __call__(self, sample: zenoh.Sample) -> None:
        recv_ns = time.time_ns()
        try:
            self.feed(sample.payload.to_bytes(), str(sample.key_expr), recv_ns)
        except Exception as e:  # a broken sample object must not kill zenoh's callback thread
            self._note_error(e)

    def feed(self, payload: bytes, key_expr: str = "", recv_ns: int | None = None) -> M | None:
        """Process one payload as if it arrived on ``key_expr``; returns the message if accepted."""
        recv_ns = time.time_ns() if recv_ns is None else recv_ns
        with self._lock:
            self.received += 1
            try:
                msg = self.codec.decode(payload)
            except MalformedMessage:
                self.malformed += 1
                return None
            last = self._last_seq.get(key_expr)
            if last is not None and msg.seq <= last:
                self.out_of_order += 1
                return None
            if last is not None:
                self.lost += msg.seq - last - 1
            self._last_seq[key_expr] = msg.seq
            self.accepted += 1
            self._latest = (msg, recv_ns)
        if self.on_message is not None:
            try:
                self.on_message(msg, recv_ns)
            except Exception as e:
                self._note_error(e)
        return msg

    def _note_error(self, e: Exception) -> None:
        self.handler_errors += 1
        if self.first_error is None:
            self.first_error = f"{type(e).__name__}: {e}"

    def latest(self) -> tuple[M, int] | None:
        """The newest accepted ``(message, recv_ns)``, or None."""
        return self._latest

    def take(self) -> tuple[M, int] | None:
        """The newest accepted ``(message, recv_ns)`` if it is new since the last take, else None."""
        with self._lock:
            latest = self._latest
            if latest is None or latest is self._taken:
                return None
            self._taken = latest
            return latest

    def stats(self) -> dict[str, int]:
        return {
            "received": self.received,
            "accepted": self.accepted,
            "malformed": self.malformed,
            "out_of_order": self.out_of_order,
            "lost": self.lost,
            "handler_errors": self.handler_errors,
        }

    def close(self) -> None:
        if self._sub is not None:
            self._sub.undeclare()
            self._sub = None
