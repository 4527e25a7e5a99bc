"""``evaluate --ray`` and ``sweep --ray`` against a real local Ray cluster (``ray start --head`` on loopback, 2 CPUs,
no dashboard, a throw-away auth token). Skipped without the cluster extra (Ray needs Python >= 3.10)."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from mission.cli import main
from tests.fieldste.test_evaluate import _strip_timing

ray = pytest.importorskip("ray", reason="the cluster extra (Ray) is not installed")

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalCluster:
    """``ray start --head --block`` as a child process; SIGTERM makes it stop every process it started."""

    def __init__(self, cpus: int = 2, timeout_s: float = 900.0):
        self.dir = Path(tempfile.mkdtemp(prefix="fray", dir="/tmp"))  # unix socket paths must stay short
        self.port = _free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.env = dict(os.environ, RAY_AUTH_TOKEN=secrets.token_hex(32),
                        RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0",  # the node's address is 127.0.0.1
                        RAY_USAGE_STATS_ENABLED="0", RAY_worker_register_timeout_seconds="600",
                        RAY_raylet_start_wait_time_s="600")  # a loaded 2-core machine starts slowly
        self.env.pop("RAY_ADDRESS", None)
        ray_cli = Path(sys.executable).parent / "ray"
        self.log = open(self.dir / "head.log", "wb")
        self.proc = subprocess.Popen(
            [str(ray_cli), "start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port", str(self.port),
             "--num-cpus", str(cpus), "--include-dashboard", "false", "--disable-usage-stats",
             "--temp-dir", str(self.dir), "--object-store-memory", str(100 * 2**20),
             "--dashboard-agent-listen-port", str(_free_port())],
            stdout=self.log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=self.env)
        deadline = time.monotonic() + timeout_s
        while b"Ray runtime started" not in (self.dir / "head.log").read_bytes():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                text = (self.dir / "head.log").read_text(errors="replace")[-3000:]
                self.close()
                pytest.fail(f"ray start --head did not come up:\n{text}")
            time.sleep(0.5)

    def fieldste(self, *args: str, timeout: float = 900.0) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "mission.cli", *args], env=self.env, capture_output=True,
                              text=True, timeout=timeout, cwd=str(ROOT))

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(120)
            except subprocess.TimeoutExpired:  # pragma: no cover
                self.proc.kill()
                self.proc.wait()
        self.log.close()
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture(scope="module")
def cluster():
    c = LocalCluster()
    yield c
    c.close()


@pytest.mark.timeout(1200)
def test_ray_evaluation_gives_the_json_of_a_local_run_with_the_same_seed(cluster, tmp_path):
    local, remote = tmp_path / "local.json", tmp_path / "ray.json"
    args = ["evaluate", "--env", "env1", "--policy", "infotaxis", "--episodes", "6", "--seed", "4"]
    assert main(args + ["--json", str(local), "--no-progress"]) == 0
    res = cluster.fieldste(*args, "--json", str(remote), "--ray", cluster.address)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "6/6 success" in res.stderr  # the same progress bar
    assert "infotaxis (this run)" in res.stdout
    a, b = json.loads(local.read_text()), json.loads(remote.read_text())
    assert _strip_timing(a) == _strip_timing(b)
    assert a["episodes"] == 6 and [e["index"] for e in b["episodes_detail"]] == list(range(6))


@pytest.mark.timeout(1200)
def test_ray_evaluation_of_a_broken_model_stops_with_the_clear_error_of_a_local_run(cluster, tmp_path):
    model = tmp_path / "broken.onnx"
    model.write_bytes(b"not an onnx model")
    res = cluster.fieldste("evaluate", "--env", "env1", "--policy", f"onnx:{model}", "--episodes", "2",
                           "--no-progress", "--ray", cluster.address)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr and str(model) in res.stderr


def test_ray_without_a_cluster_at_the_address_is_a_clear_error(capsys):
    port = _free_port()
    rc = main(["evaluate", "--episodes", "1", "--no-progress", "--ray", f"127.0.0.1:{port}"])
    err = capsys.readouterr().err
    assert rc == 2
    assert f"--ray 127.0.0.1:{port}: no Ray head answers there" in err and "ray start --head" in err


def test_ray_address_that_is_not_host_port_is_a_clear_error(capsys):
    assert main(["evaluate", "--episodes", "1", "--no-progress", "--ray", "somewhere"]) == 2
    assert "--ray somewhere: expected HOST:PORT" in capsys.readouterr().err


def test_ray_and_workers_together_are_refused(capsys):
    assert main(["evaluate", "--episodes", "1", "--no-progress", "--ray", "--workers", "2"]) == 2
    assert "--ray and --workers: choose one" in capsys.readouterr().err
