"""Dask distributed: a real scheduler and two workers on loopback; one worker killed mid-run.

Every object must end ``done`` exactly once: one catalog row, one grasp file matching its checksum,
no second entry from a retried task.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

from .conftest import VENV_BIN, assert_consistent, env, qdgset_exe, write_toml

pytestmark = pytest.mark.cluster
distributed = pytest.importorskip("distributed", reason="the 'cluster' extra (dask distributed) is not installed")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, timeout: float) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.2)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port} after {timeout} s")


def _dask() -> str:
    exe = VENV_BIN / "dask"
    if not exe.exists():
        pytest.skip("the dask command is not installed")
    return str(exe)


@pytest.fixture
def cluster(tmp_path):
    """``(address, {worker name: Popen})``: a scheduler and workers w1, w2 (one thread each, no nanny)."""
    procs: list[subprocess.Popen] = []
    logs = []

    def start(args, name):
        log = open(tmp_path / f"{name}.log", "wb")
        logs.append(log)
        p = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=env(), start_new_session=True)
        procs.append(p)
        return p

    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    try:
        start([_dask(), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], "scheduler")
        _wait_port(port, 60)
        workers = {}
        for name in ("w1", "w2"):
            workers[name] = start(
                [_dask(), "worker", addr, "--nthreads", "1", "--nworkers", "1", "--no-nanny", "--name", name,
                 "--host", "127.0.0.1", "--no-dashboard", "--death-timeout", "60", "--memory-limit", "0"],
                name,
            )
        with distributed.Client(addr, timeout="30s") as c:
            c.wait_for_workers(2, timeout=90)
        yield addr, workers
    finally:
        for p in procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for p in procs:
            try:  # a worker that lost its peer may linger past SIGTERM; nothing of it is needed any more
                p.wait(timeout=1)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        for log in logs:
            log.close()


def test_dask_run_with_a_killed_worker_finishes_every_object_once(tmp_path, boxes, cluster):
    addr, workers = cluster
    cfg = write_toml(tmp_path / "job.toml", boxes, k=1, budget=200)
    out = tmp_path / "out"
    cmd = qdgset_exe() + ["generate", str(cfg), "--out", str(out), "--scheduler", addr, "--quiet"]
    driver = subprocess.Popen(cmd, env=env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    killed = False
    try:
        with distributed.Client(addr, timeout="30s") as c:
            deadline = time.time() + 240
            while time.time() < deadline and driver.poll() is None:
                info = c.scheduler_info()["workers"]
                by_name = {w["name"]: a for a, w in info.items()}
                busy = c.processing()
                # kill w1 while it works on an object search (not a quick mesh preparation)
                mine = [str(k) for k in busy.get(by_name.get("w1"), ()) if "qdgset-object-" in str(k)]
                if mine:
                    time.sleep(0.5)  # well inside the task
                    lost_key = mine[0]
                    workers["w1"].send_signal(signal.SIGKILL)
                    killed = True
                    break
                time.sleep(0.05)
        assert killed, "worker w1 never got an object to work on"
        stdout, _ = driver.communicate(timeout=300)
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait()
    assert driver.returncode == 0, stdout
    summary = json.loads((out / "run_summary.json").read_text())
    assert summary["executor"]["executor"] == "dask"
    assert summary["catalog"] == {"pending": 0, "running": 0, "done": 6, "failed": 0}, summary["failures"]
    assert summary["this_run"]["objects_finished"] == 6
    assert_consistent(out)  # one row, one grasp file, matching checksums, for every object
    from qdgset.dataset.catalog import open_catalog

    with open_catalog(out) as cat:
        rows = cat.objects()
        assert len(rows) == 6 and all(r.attempts == 1 for r in rows)  # claimed once; a lost task is resubmitted, not re-claimed
        assert len({r.grasp_file for r in rows}) == 6
        # the object w1 was working on when it died was finished by w2
        name = lost_key[len("qdgset-object-"):].rsplit("-", 2)[0]
        rec = cat.get(name)
        assert rec.status == "done" and rec.worker.endswith(f":{workers['w2'].pid}"), (name, rec.worker)
