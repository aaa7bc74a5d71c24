"""Campaigns give the same results whatever runs them: this process, a process pool of 2, and a real
local Dask cluster (``dask scheduler`` and ``dask worker`` as separate processes, over TCP on
127.0.0.1). Same seeds -> results.json byte-identical apart from its ``run`` block (engine, workers,
timing)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from helpers import CONFIG
from quad_bringup.cli import main
from test_certify import certify_file

pytestmark = pytest.mark.timeout(300)
BIN = Path(sys.executable).parent
SMALL = {"flight_s": "3.0", "settle_s": "1.0", "chunk_flights": "4", "worst_plotted": "2",
         "latency_s": "[0.005, 0.08]", "score_from_s": "0.5"}


def without_run(path: Path) -> str:
    res = json.loads(path.read_text())
    res.pop("run")
    return json.dumps(res, indent=1)


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """A scheduler and a worker process with two worker processes of one thread each, started like a
    user starts them; torn down by process group."""
    d = tmp_path_factory.mktemp("dask")
    sched_file = d / "scheduler.json"
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], env=env, start_new_session=True,
                              stdout=open(d / "scheduler.log", "w"), stderr=subprocess.STDOUT)]
    try:
        t0, address = time.monotonic(), None
        while address is None and time.monotonic() - t0 < 60:       # the file can be seen half written
            try:
                address = json.loads(sched_file.read_text())["address"]
            except (OSError, ValueError, KeyError):
                time.sleep(0.2)
        assert address, (d / "scheduler.log").read_text()
        procs.append(subprocess.Popen([str(BIN / "dask"), "worker", address, "--nworkers", "2", "--nthreads", "1",
                                       "--no-dashboard", "--host", "127.0.0.1"], env=env, start_new_session=True,
                                      stdout=open(d / "worker.log", "w"), stderr=subprocess.STDOUT))
        from distributed import Client
        with Client(address, timeout=60) as c:
            c.wait_for_workers(2, timeout=120)
        yield address
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def test_results_are_identical_on_every_engine_and_worker_count(tmp_path, dask_cluster):
    cf = certify_file(tmp_path, **SMALL)
    runs = {"in-process": ["--workers", "1"], "pool-2": ["--workers", "2"], "dask": ["--scheduler", dask_cluster]}
    out = {}
    for name, extra in runs.items():
        out[name] = tmp_path / name
        assert main(["gains", "certify", "--controller", str(CONFIG / "controller_tracking_75hz.yaml"),
                     "--samples", "18", "--out", str(out[name]), "--certify", cf, "--quiet", *extra]) == 0
    texts = {k: without_run(v / "results.json") for k, v in out.items()}
    assert texts["in-process"] == texts["pool-2"] == texts["dask"]
    engines = {k: json.loads((v / "results.json").read_text())["run"] for k, v in out.items()}
    assert engines["in-process"]["engine"] == "in-process" and engines["pool-2"]["workers"] == 2
    assert engines["dask"]["engine"] == "dask" and engines["dask"]["workers"] == 2
    res = json.loads((out["dask"] / "results.json").read_text())
    assert 0 < res["summary"]["all"]["passed"] < 18           # a result with both outcomes in it
