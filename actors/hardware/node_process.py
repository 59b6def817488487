"""Run a rig node (plant, controller, ...) in its own OS process, as separate boxes are on a real rig.

A node is a picklable object with ``setup(session)`` (declare publishers/subscribers) and
``run(stop) -> dict`` (the real-time loop; returns its statistics). The child opens its own
client session to the hub, calls ``setup``, reports ready, waits for *go* (so every node starts its
clock together), runs until ``stop`` is set or the node returns, and sends its statistics back.
Processes are spawned, never forked: a forked Zenoh runtime would be broken.

The same node objects can be hosted by Ray actors (``ray.remote(num_cpus=0.5)``); plain processes
are used here because a rig run must not wait for, or depend on, a cluster.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback
from typing import Any

from dexray.cluster.bus import open_session


def _child_main(node: Any, endpoint: str, conn, go, stop) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    session = None
    try:
        session = open_session(endpoint, "node")
        node.setup(session)
        conn.send(("ready", None))
        while not go.wait(0.1):
            if stop.is_set():
                conn.send(("done", {}))
                return
        conn.send(("done", node.run(stop)))
    except BaseException as e:  # report, do not hang the parent
        conn.send(("error", f"{type(e).__name__}: {e}\n{traceback.format_exc()}"))
    finally:
        if session is not None:
            session.close()
        conn.close()


class NodeProcess:
    """``p = NodeProcess(node, endpoint).start(); p.wait_ready(); p.go(); ...; stats = p.stop()``
    (`start_together` and `stop_all` do it for a rig's nodes)."""

    def __init__(self, node: Any, endpoint: str, name: str | None = None) -> None:
        self.node, self.endpoint = node, endpoint
        self.name = name or type(node).__name__
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe(duplex=False)
        self._go, self._stop = ctx.Event(), ctx.Event()
        self._proc = ctx.Process(
            target=_child_main,
            args=(node, endpoint, child, self._go, self._stop),
            name=self.name,
            daemon=True,
        )
        self._child_conn = child
        self._result: dict | None = None

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    def start(self) -> NodeProcess:
        self._proc.start()
        self._child_conn.close()
        return self

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        if not self._conn.poll(timeout_s):
            self.kill()
            raise RuntimeError(f"node {self.name} did not become ready within {timeout_s} s")
        kind, payload = self._conn.recv()
        if kind == "error":
            self.kill()
            raise RuntimeError(f"node {self.name} failed to start: {payload}")

    def go(self) -> None:
        self._go.set()

    def stop(self, timeout_s: float = 15.0) -> dict:
        """Ask the node to stop and return its statistics (raises if it crashed)."""
        if self._result is not None:
            return self._result
        self._stop.set()
        if not self._conn.poll(timeout_s):
            self.kill()
            raise RuntimeError(f"node {self.name} did not stop within {timeout_s} s")
        kind, payload = self._conn.recv()
        self._proc.join(5.0)
        if self._proc.is_alive():
            self.kill()
        if kind == "error":
            raise RuntimeError(f"node {self.name} crashed: {payload}")
        self._result = payload
        return payload

    def is_alive(self) -> bool:
        return self._proc.is_alive()

    def kill(self) -> None:
        if self._proc.is_alive():
            self._proc.kill()
        self._proc.join(5.0)


def start_together(nodes: list[NodeProcess], ready_timeout_s: float = 30.0) -> int:
    """Start the nodes, wait until every one is ready, then let them go at once so their clocks start
    together; returns time.time_ns() just before the go (the run's t = 0)."""
    for n in nodes:
        n.start()
    for n in nodes:
        n.wait_ready(ready_timeout_s)
    time.sleep(0.3)  # subscriptions reach the hub before the first message
    t0_ns = time.time_ns()
    for n in nodes:
        n.go()
    return t0_ns


def stop_all(nodes: list[NodeProcess]) -> dict[str, dict]:
    """Each node's statistics by name; a node that crashed or hung is killed and gets ``{"error": ...}``
    (its first line), so closing a rig never stops half-way."""
    stats = {}
    for n in nodes:
        try:
            stats[n.name] = n.stop()
        except RuntimeError as e:
            stats[n.name] = {"error": str(e).splitlines()[0]}
            n.kill()
    return stats
