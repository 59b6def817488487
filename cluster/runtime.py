"""Connecting to Ray: an existing cluster when one is named, else the embedded two-core one.

Ray 2.61 turns token authentication on unless `RAY_AUTH_MODE=disabled`; a bare `ray.init()` creates
`~/.ray/auth_token` if missing, and clients of an existing cluster read the same file (or
`RAY_AUTH_TOKEN` / `RAY_AUTH_TOKEN_PATH`). We set `RAY_AUTH_MODE=token` when it is unset so the
mode does not depend on Ray's default, and never turn it off.
"""

from __future__ import annotations

import math
import os
import socket
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from dexray.cluster.errors import UserError

REACH_TIMEOUT_S = 2.0
_EPS = 1e-9
_connection: Connection | None = None


@dataclass(frozen=True)
class Connection:
    """Where this process is connected: the cluster's GCS address, and whether we started it."""

    address: str
    embedded: bool


def connect(
    address: str | None = None, num_cpus: int = 2, dashboard: bool = False, quiet: bool = True
) -> Connection:
    """Connect once: to `address` or `RAY_ADDRESS` if given, else start the embedded local cluster.

    A second call (or a call inside a `ray job submit` driver that already ran `ray.init`) returns
    the existing connection. An unreachable address is a UserError within about two seconds.
    """
    import ray

    global _connection
    os.environ.setdefault("RAY_AUTH_MODE", "token")
    if ray.is_initialized():
        current = _current_address()
        if _connection is None or _connection.address != current:  # ray.init ran elsewhere
            _connection = Connection(current, embedded=False)
        return _connection
    address = address or os.environ.get("RAY_ADDRESS") or None
    kwargs = {"logging_level": "WARNING", "log_to_driver": True} if quiet else {}
    if address:
        _check_reachable(address)
        try:
            ray.init(address=address, **kwargs)
        except ray.exceptions.AuthenticationError as e:
            raise UserError(
                f"Ray cluster at {address} rejected this client's token ({_first_line(e)}); "
                "set RAY_AUTH_TOKEN or copy the cluster's ~/.ray/auth_token"
            ) from None
        except (ConnectionError, TimeoutError) as e:
            raise UserError(f"cannot connect to Ray cluster at {address}: {_first_line(e)}") from None
        _connection = Connection(_current_address(), embedded=False)
        return _connection
    ray.init(
        num_cpus=num_cpus,
        include_dashboard=dashboard,
        dashboard_host="127.0.0.1",
        **kwargs,
    )
    _connection = Connection(_current_address(), embedded=True)
    return _connection


def _current_address() -> str:
    import ray

    try:
        return ray.get_runtime_context().gcs_address
    except Exception:
        return ""


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def _host_port(address: str) -> tuple[str, int] | None:
    """(host, port) of a GCS or `ray://` address; None for `auto`/`local`, which Ray resolves."""
    text = address.strip()
    if text in ("auto", "local"):
        return None
    if text.startswith(("http://", "https://")):
        raise UserError(
            f"{address} is a dashboard (job submission) URL; pass the cluster's GCS address host:port "
            "or ray://host:port"
        )
    text = text.removeprefix("ray://").rstrip("/")
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise UserError(f"Ray address {address!r} is not host:port, ray://host:port or 'auto'")
    return host.strip("[]"), int(port)


def _check_reachable(address: str, timeout_s: float = REACH_TIMEOUT_S) -> None:
    target = _host_port(address)
    if target is None:
        return
    try:
        with socket.create_connection(target, timeout=timeout_s):
            pass
    except OSError as e:
        reason = "timed out" if isinstance(e, TimeoutError) else (e.strerror or type(e).__name__)
        raise UserError(f"Ray cluster at {address} is not reachable ({reason})") from None


# ---------------------------------------------------------------------------------------------
# Does a configuration fit?


@dataclass(frozen=True)
class Demand:
    """`count` actors (or tasks) called `name`, each asking for `resources` (`{"CPU": 0.5}`)."""

    name: str
    resources: Mapping[str, float] = field(default_factory=dict)
    count: int = 1


def cluster_nodes() -> list[dict[str, float]]:
    """Total resources of each alive node of the connected cluster."""
    import ray

    return [dict(n["Resources"]) for n in ray.nodes() if n.get("Alive")]


def check_fits(demands: Sequence[Demand], nodes: Sequence[Mapping[str, float]] | None = None) -> None:
    """Raise UserError naming the shortfall when `demands` cannot all be placed on `nodes` at once.

    Ray would otherwise queue what does not fit and wait for ever. `nodes` defaults to the
    connected cluster; packing is first-fit by decreasing size, which is what a small
    configuration needs to be told about (a too-big actor, or too many of them).
    """
    if nodes is None:
        nodes = cluster_nodes()
    free = [dict(n) for n in nodes]
    items = [
        (d.name, {k: float(v) for k, v in d.resources.items() if v}) for d in demands for _ in range(d.count)
    ]

    needed: dict[str, float] = {}
    for _, res in items:
        for k, v in res.items():
            needed[k] = needed.get(k, 0.0) + v
    for k, v in sorted(needed.items()):
        have = sum(n.get(k, 0.0) for n in nodes)
        if v > have + _EPS:
            raise UserError(
                f"this configuration needs {_amount(k, v)} but the cluster has {_amount(k, have)} "
                f"({_breakdown(demands, k)}); use fewer or smaller actors (fractional num_cpus)"
            )

    items.sort(key=lambda it: (-it[1].get("CPU", 0.0), -sum(it[1].values())))
    for name, res in items:
        for n in free:
            if all(n.get(k, 0.0) + _EPS >= v for k, v in res.items()):
                for k, v in res.items():
                    n[k] = n.get(k, 0.0) - v
                break
        else:
            largest = max(nodes, key=lambda n: n.get("CPU", 0.0), default={})
            want = ", ".join(_amount(k, v) for k, v in sorted(res.items()))
            have = ", ".join(_amount(k, largest.get(k, 0.0)) for k in sorted(res))
            raise UserError(
                f"actor {name!r} asks for {want}, which no node can still hold "
                f"(largest node: {have}); the actors do not pack onto the cluster's nodes"
            )


def _amount(key: str, value: float) -> str:
    if key == "memory" or key == "object_store_memory":
        return f"{value / 2**30:.3g} GiB {key}"
    shown = f"{value:g}" if not math.isinf(value) else "inf"
    return f"{shown} {key}"


def _breakdown(demands: Sequence[Demand], key: str) -> str:
    parts = []
    for d in demands:
        v = float(d.resources.get(key, 0.0))
        if v:
            parts.append(f"{d.count} x {d.name} {v:g}" if d.count != 1 else f"{d.name} {v:g}")
    return ", ".join(parts)
