"""`dexray cluster up | down | status`: a local Ray head that dexray starts, records and stops itself.

`ray stop` ends every Ray process on the machine, other people's included. So `up` runs
`ray start --head --block` as the leader of a new session, and `down` signals only the processes
of that session (or naming its private temp dir), checked against the start time recorded in
the state file so a reused pid is never hit.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from dataclasses import asdict, dataclass, field
from pathlib import Path

import typer

from dexray.cluster.errors import UserError
from dexray.cluster.rundir import atomic_write_text

app = typer.Typer(help="A local Ray head for dexray jobs (token auth on, dashboard on 127.0.0.1).")

STATE_FILE = "cluster.json"
LOG_FILE = "cluster-head.log"
DEFAULT_PORT = 6379
DEFAULT_DASHBOARD_PORT = 8265


def default_state_dir() -> Path:
    return Path(os.environ.get("DEXRAY_STATE_DIR", "~/.dexray")).expanduser()


@dataclass
class HeadState:
    """What `up` started, as written to `<state_dir>/cluster.json`."""

    pid: int
    start_ticks: int
    address: str
    dashboard_url: str
    temp_dir: str
    log_path: str
    num_cpus: int
    ports: dict[str, int] = field(default_factory=dict)
    started_at: float = 0.0

    @property
    def submit_line(self) -> str:
        return f"ray job submit --address {self.dashboard_url} -- dexray <command> ..."


# ---------------------------------------------------------------------------------------------
# Processes


def _proc_stat(pid: int) -> tuple[int, int] | None:
    """(session id, start time in clock ticks) of `pid`, or None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    fields = text[text.rindex(")") + 2 :].split()
    if fields[0] == "Z":
        return None
    return int(fields[3]), int(fields[19])


def _argv(pid: int) -> list[str]:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return []
    return raw.decode(errors="replace").split("\0")


def _is_ours(argv: list[str], temp_dir: str) -> bool:
    """A process of this Python environment's Ray that names the head's private temp dir."""
    return bool(argv) and argv[0].startswith(sys.prefix) and any(temp_dir in a for a in argv)


def _alive(state: HeadState) -> bool:
    stat = _proc_stat(state.pid)
    return stat is not None and stat[1] == state.start_ticks


def head_processes(state: HeadState) -> list[int]:
    """Live pids of this head: its session, plus anything naming its private temp dir."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        pid = int(entry.name)
        stat = _proc_stat(pid)
        if stat is None or pid == os.getpid():
            continue
        sid, ticks = stat
        if ticks < state.start_ticks:
            continue
        if sid == state.pid or _is_ours(_argv(pid), state.temp_dir):
            pids.append(pid)
    return pids


def _signal(pids: list[int], sig: int) -> None:
    for pid in pids:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, sig)


# ---------------------------------------------------------------------------------------------
# State file


def load_state(state_dir: Path) -> HeadState | None:
    path = state_dir / STATE_FILE
    if not path.is_file():
        return None
    try:
        return HeadState(**json.loads(path.read_text()))
    except (ValueError, TypeError) as e:
        raise UserError(
            f"malformed cluster state file {path}: {e}; remove it if no head is running"
        ) from None


def _save_state(state_dir: Path, state: HeadState) -> None:
    atomic_write_text(state_dir / STATE_FILE, json.dumps(asdict(state), indent=2) + "\n")


# ---------------------------------------------------------------------------------------------
# Ports, token, readiness


def _pick_ports(port: int | None, dashboard_port: int | None) -> dict[str, int]:
    """Free ports for every listener Ray would otherwise put on a fixed default, held until chosen."""
    held: list[socket.socket] = []

    def grab(preferred: int | None, explicit: bool, what: str) -> int:
        for candidate in ([preferred] if preferred else []) + [0]:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                s.bind(("", candidate))
            except OSError:
                s.close()
                if explicit:
                    raise UserError(f"{what} port {candidate} is already in use; pick another") from None
                continue
            held.append(s)
            return s.getsockname()[1]
        raise UserError(f"no free port for {what}")

    try:
        ports = {
            "port": grab(port or DEFAULT_PORT, port is not None, "GCS"),
            "dashboard_port": grab(
                dashboard_port or DEFAULT_DASHBOARD_PORT, dashboard_port is not None, "dashboard"
            ),
        }
        for name in (
            "ray_client_server_port",
            "node_manager_port",
            "object_manager_port",
            "dashboard_agent_listen_port",
            "dashboard_agent_grpc_port",
            "runtime_env_agent_port",
            "metrics_export_port",
        ):
            ports[name] = grab(None, False, name)
    finally:
        for s in held:
            s.close()
    return ports


def _token_path(env: dict[str, str]) -> Path:
    return Path(env.get("RAY_AUTH_TOKEN_PATH") or Path.home() / ".ray" / "auth_token").expanduser()


def _read_token(env: dict[str, str]) -> str | None:
    if env.get("RAY_AUTH_TOKEN"):
        return env["RAY_AUTH_TOKEN"].strip()
    path = _token_path(env)
    return path.read_text().strip() if path.is_file() else None


def _ensure_token(ray_exe: str, env: dict[str, str]) -> str:
    """The cluster token; created with `ray get-auth-token --generate` when there is none yet."""
    token = _read_token(env)
    if token:
        return token
    if env.get("RAY_AUTH_TOKEN_PATH"):
        raise UserError(f"RAY_AUTH_TOKEN_PATH names {_token_path(env)}, which does not exist")
    subprocess.run(
        [ray_exe, "get-auth-token", "--generate"], env=env, check=True, capture_output=True, timeout=60
    )
    token = _read_token(env)
    if not token:
        raise UserError(f"`ray get-auth-token --generate` did not create {_token_path(env)}")
    return token


def _http_get(url: str, token: str, timeout_s: float = 2.0) -> tuple[int, bytes]:
    req = urllib.request.Request(url, headers={"Authorization": f"Bearer {token}"})
    try:
        with urllib.request.urlopen(req, timeout=timeout_s) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, b""
    except (urllib.error.URLError, OSError):
        return 0, b""


def _tail(path: Path, n: int = 5) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return " | ".join(lines[-n:])


# ---------------------------------------------------------------------------------------------
# up / down / status as functions (the commands below print their results)


def start_head(
    state_dir: Path | None = None,
    num_cpus: int = 2,
    port: int | None = None,
    dashboard_port: int | None = None,
    timeout_s: float = 120.0,
) -> HeadState:
    """Start a local Ray head in its own session and record it; UserError if one is already up."""
    state_dir = state_dir or default_state_dir()
    old = load_state(state_dir)
    if old is not None and _alive(old):
        raise UserError(
            f"a dexray cluster is already up at {old.address} (pid {old.pid}); run `dexray cluster down`"
        )
    if old is not None:
        stop_head(state_dir, timeout_s=10.0)  # a crashed head: clear what is left of it
    state_dir.mkdir(parents=True, exist_ok=True)

    bin_dir = Path(sys.executable).parent
    ray_exe = shutil.which("ray", path=str(bin_dir)) or shutil.which("ray")
    if ray_exe is None:
        raise UserError("the `ray` command is not installed next to this python; install ray[default]")
    env = dict(os.environ)
    env["RAY_AUTH_MODE"] = "token"
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    # Job entrypoints run `python` / `dexray`: make them this environment's.
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    env.pop("RAY_ADDRESS", None)
    token = _ensure_token(ray_exe, env)

    ports = _pick_ports(port, dashboard_port)
    # Short, private and per-port: Ray's unix sockets live under it (paths are length-limited),
    # `ray.init("auto")` elsewhere does not find this head, and `down` can recognise its processes.
    temp_dir = Path(tempfile.gettempdir()) / f"dexray-ray-{ports['port']}"
    cmd = [ray_exe, "start", "--head", "--block", "--num-cpus", str(int(num_cpus))]
    cmd += ["--dashboard-host", "127.0.0.1", "--include-dashboard", "true", "--temp-dir", str(temp_dir)]
    cmd += ["--disable-usage-stats"]
    for name, value in ports.items():
        cmd += [f"--{name.replace('_', '-')}", str(value)]
    log_path = state_dir / LOG_FILE
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            env=env,
            start_new_session=True,
        )
    stat = _proc_stat(proc.pid)
    state = HeadState(
        pid=proc.pid,
        start_ticks=stat[1] if stat else 0,
        address="",
        dashboard_url=f"http://127.0.0.1:{ports['dashboard_port']}",
        temp_dir=str(temp_dir),
        log_path=str(log_path),
        num_cpus=int(num_cpus),
        ports=ports,
        started_at=time.time(),
    )
    # Record first, so `down` can clean up even if we are interrupted while waiting.
    _save_state(state_dir, state)

    deadline = time.monotonic() + timeout_s
    address_file = temp_dir / "ray_current_cluster"
    while True:
        if proc.poll() is not None:
            (state_dir / STATE_FILE).unlink(missing_ok=True)
            _signal(head_processes(state), signal.SIGKILL)
            raise UserError(
                f"ray start exited with status {proc.returncode}: {_tail(log_path)} (log: {log_path})"
            )
        status, _ = _http_get(f"{state.dashboard_url}/api/jobs/", token)
        if status == 200 and address_file.is_file():
            break
        if time.monotonic() > deadline:
            stop_head(state_dir)
            raise UserError(f"Ray head did not come up within {timeout_s:g} s (log: {log_path})")
        time.sleep(0.5)
    state.address = address_file.read_text().strip()
    _save_state(state_dir, state)
    return state


def stop_head(state_dir: Path | None = None, timeout_s: float = 30.0) -> int:
    """Stop the recorded head and only its processes; returns how many were signalled."""
    state_dir = state_dir or default_state_dir()
    state = load_state(state_dir)
    if state is None:
        raise UserError(f"no dexray cluster is up (no {state_dir / STATE_FILE})")
    pids = head_processes(state)
    if _alive(state):
        # The `ray start --block` supervisor drains and stops its children on SIGTERM.
        _signal([state.pid], signal.SIGTERM)
    else:
        _signal(pids, signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    while head_processes(state) and time.monotonic() < deadline:
        time.sleep(0.25)
    left = head_processes(state)
    if left:
        _signal(left, signal.SIGKILL)
    (state_dir / STATE_FILE).unlink(missing_ok=True)
    shutil.rmtree(state.temp_dir, ignore_errors=True)
    return len(set(pids) | set(left))


def head_status(state_dir: Path | None = None) -> tuple[HeadState, dict[str, float]]:
    """The recorded head and its cluster's total resources; UserError when it is not up."""
    state_dir = state_dir or default_state_dir()
    state = load_state(state_dir)
    if state is None:
        raise UserError(f"no dexray cluster is up (no {state_dir / STATE_FILE})")
    if not _alive(state):
        raise UserError(
            f"the dexray cluster recorded in {state_dir / STATE_FILE} is gone; run `dexray cluster down`"
        )
    token = _read_token(dict(os.environ)) or ""
    code, body = _http_get(f"{state.dashboard_url}/api/v0/nodes?limit=100&detail=true", token, timeout_s=5.0)
    resources: dict[str, float] = {}
    if code == 200:
        nodes = json.loads(body).get("data", {}).get("result", {}).get("result", [])
        for node in nodes:
            if node.get("state") == "ALIVE":
                for k, v in (node.get("resources_total") or {}).items():
                    resources[k] = resources.get(k, 0.0) + float(v)
    return state, resources


# ---------------------------------------------------------------------------------------------
# Commands

_STATE_DIR_OPT = typer.Option(
    None, "--state-dir", envvar="DEXRAY_STATE_DIR", help="Where the head's state file lives [~/.dexray]."
)


@app.command()
def up(
    num_cpus: int = typer.Option(2, "--num-cpus", help="CPUs the head offers."),
    port: int = typer.Option(None, "--port", help="GCS port [6379, or a free one if taken]."),
    dashboard_port: int = typer.Option(None, "--dashboard-port", help="Dashboard/jobs port [8265, or free]."),
    state_dir: Path = _STATE_DIR_OPT,
) -> None:
    """Start a local Ray head (token auth on, dashboard and jobs API on 127.0.0.1)."""
    state = start_head(state_dir, num_cpus=num_cpus, port=port, dashboard_port=dashboard_port)
    typer.echo(f"dexray cluster up: address {state.address}, {state.num_cpus:g} CPUs, pid {state.pid}")
    typer.echo(f"dashboard: {state.dashboard_url}")
    typer.echo(f"submit:    {state.submit_line}")
    typer.echo(f"or:        RAY_ADDRESS={state.address} dexray <command> ...")
    typer.echo("stop with: dexray cluster down")


@app.command()
def down(state_dir: Path = _STATE_DIR_OPT) -> None:
    """Stop the head that `up` started (and nothing else)."""
    n = stop_head(state_dir)
    typer.echo(f"dexray cluster down ({n} processes stopped)")


@app.command()
def status(state_dir: Path = _STATE_DIR_OPT) -> None:
    """Show whether the head is up, where, and its resources."""
    state, resources = head_status(state_dir)
    uptime = time.time() - state.started_at
    typer.echo(f"dexray cluster up: address {state.address}, pid {state.pid}, up {uptime:.0f} s")
    typer.echo(f"dashboard: {state.dashboard_url}")
    if resources:
        shown = {k: v for k, v in resources.items() if not k.startswith("node:")}
        typer.echo("resources: " + ", ".join(_fmt_resource(k, v) for k, v in sorted(shown.items())))
    else:
        typer.echo("resources: unavailable (dashboard did not answer)")


def _fmt_resource(key: str, value: float) -> str:
    if "memory" in key:
        return f"{key} {value / 2**30:.1f} GiB"
    return f"{key} {value:g}"
