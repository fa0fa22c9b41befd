"""The process pool when a worker process dies: the inputs in flight run again alone; the one that
took its worker down twice fails, the others finish."""

from __future__ import annotations

import errno
import os
import signal
import threading
import time

import pytest

from gins import profile
from gins.batch.executors import DIED, Pool
from gins.batch.worker import Settings

from .conftest import PROFILE


def _task(tmp_path, rel: str, path) -> dict:
    return {"rel": rel, "key": rel.replace("/", "_"), "kind": "mcap", "files": [str(path)], "glider": "g",
            "sha256": "0" * 64, "settings": Settings(filters=("ekf-rk4",)).as_dict(), "profile_sha": "p",
            "version": "test", "staging": str(tmp_path / "staging" / rel.replace("/", "_")), "quiet": True}


def test_a_worker_killed_twice_fails_its_input_alone(ref, tmp_path, sim_logs):
    # (ref first: its run compiles the kernels into numba's cache, which the pool processes load)
    fifo = tmp_path / "stuck.mcap"
    os.mkfifo(fifo)                      # reading it blocks until we open it: the worker is then on it
    pool = Pool(2)
    kills = []
    stop = threading.Event()

    def killer():
        deadline = time.monotonic() + 240
        while len(kills) < 2 and not stop.is_set() and time.monotonic() < deadline:
            try:
                fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)   # ENXIO until a worker reads it
            except OSError as exc:
                if exc.errno != errno.ENXIO:
                    raise
                time.sleep(0.05)
                continue
            for pid in list(pool._pool._processes):             # every worker of the pool dies
                os.kill(pid, signal.SIGKILL)
            kills.append(time.monotonic())
            os.close(fd)
            time.sleep(0.5)

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    tasks = [_task(tmp_path, "g/stuck.mcap", fifo), _task(tmp_path, "g/dive0002.mcap", sim_logs["dr"])]
    try:
        results = {r["input"]: r for r in pool.run(tasks, profile.load(PROFILE))}
    finally:
        stop.set()
        pool.close()
        t.join(10)
    assert len(kills) == 2
    assert results["g/stuck.mcap"]["ok"] is False and results["g/stuck.mcap"]["error"] == DIED
    assert results["g/dive0002.mcap"]["ok"] is True, results["g/dive0002.mcap"]["error"]
    assert results["g/dive0002.mcap"]["dives"] == [0]     # dr.mcap: no number in its name

def _echo(task: dict, profile: dict) -> dict:
    return {"input": task["rel"], "ok": profile == {"imu": [1, 2, 3], "mag": "x"}}


def test_back_to_back_dask_runs_keep_their_profile():
    """A profile dict given to scatter as it is was scattered value by value under its own keys
    ('imu', 'mag'), the same in every run: the release of one run's futures deleted the next run's
    data, and its inputs failed with 'lost dependencies' (33 of 60 here; gins batch's calibration
    run then its dive run on one client: the flaky pool/Dask test). Now none."""
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster

    from gins.batch.executors import Dask

    profile = {"imu": [1, 2, 3], "mag": "x"}
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            Client(cluster, set_as_default=False) as client:
        ex = Dask(client=client)
        results = []
        for run in range(20):
            tasks = [{"rel": f"{run}-{i}", "key": f"{run}-{i}", "glider": "g"} for i in range(3)]
            results += list(ex.run(tasks, profile, _echo))
    assert len(results) == 60
    assert [r for r in results if not r.get("ok")] == []
