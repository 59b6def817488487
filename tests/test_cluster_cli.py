"""`dexray cluster up/down/status`, `ray job submit` against it, and connecting/fitting rules."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dexray.cluster import cluster_cli
from dexray.cluster.errors import UserError
from dexray.cluster.runtime import Demand, check_fits, connect

BIN = Path(sys.executable).parent


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def _session_pids(sid: int) -> set[int]:
    pids = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            stat = cluster_cli._proc_stat(int(entry.name))
            if stat is not None and stat[0] == sid:
                pids.add(int(entry.name))
    return pids


def _kill_session(proc: subprocess.Popen) -> None:
    """Stop the independent head this test started: its supervisor, then whatever is left."""
    with contextlib.suppress(ProcessLookupError):
        os.kill(proc.pid, signal.SIGTERM)
    deadline = time.monotonic() + 20
    while _session_pids(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.25)
    for pid in _session_pids(proc.pid):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    proc.wait(timeout=10)


@pytest.fixture
def other_head(tmp_path):
    """An independent Ray head (plain `ray start`, not dexray), which `dexray cluster down` must spare."""
    gcs, *rest = _free_ports(9)
    temp_dir = Path(tempfile.gettempdir()) / f"dexray-test-other-{gcs}"
    cmd = [str(BIN / "ray"), "start", "--head", "--block", "--num-cpus", "1", "--port", str(gcs)]
    cmd += ["--include-dashboard", "false", "--temp-dir", str(temp_dir), "--disable-usage-stats"]
    names = ["ray-client-server", "node-manager", "object-manager", "dashboard-agent-listen"]
    names += ["dashboard-agent-grpc", "runtime-env-agent", "metrics-export", "dashboard"]
    for name, port in zip(names, rest):
        cmd += [f"--{name}-port", str(port)]
    env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_USAGE_STATS_ENABLED": "0"}
    with open(tmp_path / "other.log", "wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    proc.temp_dir = temp_dir
    proc.gcs_port = gcs
    try:
        # up before the test starts its own head: two heads booting at once on 2 loaded cores can
        # overrun Ray's node start-up timeout (it did once in CI)
        _wait_ready(proc)
        yield proc
    finally:
        _kill_session(proc)
        shutil.rmtree(temp_dir, ignore_errors=True)


def _wait_ready(proc: subprocess.Popen, timeout_s: float = 90) -> None:
    deadline = time.monotonic() + timeout_s
    while not (proc.temp_dir / "ray_current_cluster").is_file():
        assert proc.poll() is None, "the independent Ray head exited early"
        assert time.monotonic() < deadline, "the independent Ray head did not start"
        time.sleep(0.5)


def test_up_submit_status_down_spares_other_ray(tmp_path, other_head, monkeypatch):
    monkeypatch.setenv("RAY_AUTH_MODE", "token")
    state_dir = tmp_path / "state"
    port, dash = _free_ports(2)
    state = cluster_cli.start_head(state_dir, num_cpus=2, port=port, dashboard_port=dash)
    try:
        assert state.dashboard_url == f"http://127.0.0.1:{dash}"
        assert state.address.endswith(f":{port}")
        with pytest.raises(UserError, match="already up"):
            cluster_cli.start_head(state_dir)

        result = CliRunner().invoke(cluster_cli.app, ["status", "--state-dir", str(state_dir)])
        assert result.exit_code == 0, result.output
        assert "CPU 2" in result.output and state.address in result.output

        # A job that imports dexray and attaches through connect(), with the token found by itself.
        job = (
            "import ray; from dexray.cluster.runtime import connect; c = connect(); "
            "assert connect() == c and not c.embedded; "
            "print('dexray-job-ok', ray.cluster_resources()['CPU'])"
        )
        env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
        env.pop("RAY_ADDRESS", None)
        sub = subprocess.run(
            [str(BIN / "ray"), "job", "submit", "--address", state.dashboard_url, "--", "python", "-c", job],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert sub.returncode == 0, sub.stdout[-3000:] + sub.stderr[-3000:]
        assert "dexray-job-ok 2.0" in sub.stdout
        assert "succeeded" in sub.stdout + sub.stderr

        # A dexray pipeline command as the entrypoint: its rollout workers run on this cluster.
        bench = subprocess.run(
            [str(BIN / "ray"), "job", "submit", "--address", state.dashboard_url, "--", "dexray", "bench"]
            + ["rollout", "--env", "pendubot", "--seconds", "0.5", "--num-envs", "4"],
            env=env,
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert bench.returncode == 0, bench.stdout[-3000:] + bench.stderr[-3000:]
        assert '"ratio_workers_over_plain"' in bench.stdout

        from ray.job_submission import JobStatus, JobSubmissionClient

        client = JobSubmissionClient(state.dashboard_url)
        infos = sorted(client.list_jobs(), key=lambda i: i.start_time)
        assert [i.status for i in infos] == [JobStatus.SUCCEEDED] * 2
        assert "dexray-job-ok" in client.get_job_logs(infos[0].submission_id)
        assert '"workers_steps_per_s"' in client.get_job_logs(infos[1].submission_id)

        _wait_ready(other_head)
        other_before = _session_pids(other_head.pid)
        ours = set(cluster_cli.head_processes(state))
        assert ours and not ours & other_before
    finally:
        stopped = cluster_cli.stop_head(state_dir)

    assert stopped >= len(ours)
    assert cluster_cli.head_processes(state) == []
    assert not (state_dir / cluster_cli.STATE_FILE).exists()
    # The other head is whole: same supervisor, same processes, still serving.
    assert other_head.poll() is None
    assert other_before <= _session_pids(other_head.pid)
    with socket.create_connection(("127.0.0.1", other_head.gcs_port), timeout=2):
        pass
    with pytest.raises(UserError, match="no dexray cluster is up"):
        cluster_cli.stop_head(state_dir)
    with pytest.raises(UserError, match="no dexray cluster is up"):
        cluster_cli.head_status(state_dir)


def test_connect_to_unreachable_address_fails_fast(monkeypatch):
    (port,) = _free_ports(1)
    t0 = time.monotonic()
    with pytest.raises(UserError, match=f"127.0.0.1:{port} is not reachable"):
        connect(f"127.0.0.1:{port}")
    monkeypatch.setenv("RAY_ADDRESS", f"ray://127.0.0.1:{port}")
    with pytest.raises(UserError, match="not reachable"):
        connect()
    assert time.monotonic() - t0 < 10
    with pytest.raises(UserError, match="dashboard"):
        connect("http://127.0.0.1:8265")
    with pytest.raises(UserError, match="not host:port"):
        connect("nonsense")


def test_check_fits_names_the_shortfall():
    node = {"CPU": 2.0, "memory": 8 * 2**30}
    whole = [Demand("learner", {"CPU": 1}), Demand("replay", {"CPU": 1}), Demand("worker", {"CPU": 1}, 2)]
    with pytest.raises(UserError, match=r"needs 4 CPU but the cluster has 2 CPU.*2 x worker 1"):
        check_fits(whole, [node])
    check_fits([Demand("learner", {"CPU": 0.5}), Demand("worker", {"CPU": 0.5}, 3)], [node])
    with pytest.raises(UserError, match="needs 1 GPU but the cluster has 0 GPU"):
        check_fits([Demand("learner", {"CPU": 1, "GPU": 1})], [node])
    with pytest.raises(UserError, match="actor 'big' asks for 2 CPU"):
        check_fits([Demand("big", {"CPU": 2})], [{"CPU": 1.0}, {"CPU": 1.0}])


def test_connect_starts_embedded_cluster_with_token_auth():
    code = (
        "import ray; from dexray.cluster.runtime import connect; "
        "from ray._private.authentication.authentication_utils import is_token_auth_enabled; "
        "c = connect(); assert connect() == c; "
        "print('embedded', c.embedded, ray.cluster_resources()['CPU'], is_token_auth_enabled())"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("RAY_ADDRESS", "RAY_AUTH_MODE")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "embedded True 2.0 True" in out.stdout
