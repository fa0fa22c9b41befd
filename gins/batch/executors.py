"""Where a batch's inputs run: in this process, on a local process pool, or on a Dask cluster.

Every executor takes the same tasks (small dicts of paths and settings, see
``gins.batch.worker``; or a glider's calibration, ``gins.batch.calibration``) and the function
that runs one (``fn``, default ``process_input``), and yields the same summaries as they finish,
in completion order; the
outputs depend on the task alone, so they are the same bit for bit whichever runs them.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from gins.batch.worker import process_input
from gins.errors import InputError

log = logging.getLogger(__name__)

DIED = "the worker process died while it ran this input (killed, or out of memory)"


def _failed(task: dict, error: str) -> dict:
    return {"input": task["rel"], "ok": False, "error": error, "glider": task["glider"], "dives": [],
            "outputs": [], "epochs": 0, "warnings": [], "filters": [], "dive_rows": None,
            "read_s": 0.0, "filter_s": 0.0, "write_s": 0.0, "total_s": 0.0, "cpu_s": 0.0}


# imported once by the fork server, so that each worker process starts with them
PRELOAD = ["gins.batch.worker", "gins.batch.calibration", "gins.nav.mission",
           "gins.nav.dead_reckoning", "gins.nav.filters", "gins.align"]


def _watch_driver(driver: int, every_s: float = 1.0) -> None:
    """In a pool process: exit when the driver is gone (killed), rather than live on as an orphan."""

    def watch():
        while True:
            time.sleep(every_s)
            try:
                os.kill(driver, 0)
            except ProcessLookupError:
                os._exit(1)
            except PermissionError:
                pass

    threading.Thread(target=watch, name="gins-batch-driver-watch", daemon=True).start()


class Inline:
    """Each input in turn, in this process (``-j 1``)."""

    name = "inline"
    workers = 1

    def run(self, tasks: list[dict], profile: dict, fn: Callable = process_input) -> Iterator[dict]:
        for t in tasks:
            yield fn(t, profile)

    def close(self) -> None:
        pass


class Pool:
    """A local process pool of ``jobs`` processes (forkserver: safe beside threads).

    At most two inputs per process are in flight (one running, one queued), so when a worker
    process dies the inputs it may have been running are known: they run again, alone; one that
    kills its worker twice fails."""

    name = "pool"

    def __init__(self, jobs: int):
        self.workers = jobs
        self._pool: ProcessPoolExecutor | None = None

    def _new(self) -> ProcessPoolExecutor:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=_watch_driver,
                                         initargs=(os.getpid(),))
        return self._pool

    def run(self, tasks: list[dict], profile: dict, fn: Callable = process_input) -> Iterator[dict]:
        queue = deque(tasks)
        suspects: deque[dict] = deque()   # in flight when a worker died: run one at a time
        deaths: dict[str, int] = {}
        pool = self._new()
        running: dict = {}
        while queue or suspects or running:
            while not running and suspects:
                t = suspects.popleft()
                running[pool.submit(fn, t, profile)] = t
            while queue and not suspects and len(running) < 2 * self.workers:   # one queued per worker
                t = queue.popleft()
                running[pool.submit(fn, t, profile)] = t
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            broken = False
            for fut in done:
                t = running.pop(fut)
                try:
                    yield fut.result()
                except BrokenProcessPool:
                    broken = True
                    deaths[t["rel"]] = deaths.get(t["rel"], 0) + 1
                    if deaths[t["rel"]] >= 2:
                        yield _failed(t, DIED)
                    else:
                        suspects.append(t)
            if broken:
                for fut, t in list(running.items()):   # the others in flight die with the pool
                    running.pop(fut)
                    deaths[t["rel"]] = deaths.get(t["rel"], 0) + 1
                    suspects.append(t)
                pool = self._new()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class Dask:
    """A Dask distributed cluster: ``tcp://host:8786`` (an existing scheduler) or ``local:N`` (a
    ``LocalCluster`` of N single-threaded worker processes on this machine), or a ``Client`` given.

    The profile is scattered to the workers once; each task is a dict of paths, each result a
    summary: no log or solution goes through the scheduler. The client is never made the default:
    a default client sets ``dask.config`` ``scheduler`` for the whole process, and a client whose
    connection failed leaves it set, so a later xarray/dask computation in the same process asked
    for a distributed scheduler that was not there."""

    name = "dask"

    def __init__(self, address: str | None = None, client=None):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise InputError("--dask needs the package distributed (pip install 'gins[dask]')") from None
        self._cluster = None
        self._own = client is None
        if client is not None:
            self.client = client
        elif address and address.startswith("local:"):
            try:
                n = int(address.split(":", 1)[1])
            except ValueError:
                n = 0
            if n < 1:
                raise InputError(f"--dask {address}: expected local:N with N >= 1 workers")
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                         dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self._cluster, set_as_default=False)
        else:
            _check_reachable(address)
            try:
                self.client = Client(address, timeout=30, set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise InputError(f"--dask {address}: cannot reach the scheduler ({exc})") from None
        self.workers = max(1, sum(w.get("nthreads", 1) for w in
                                  self.client.scheduler_info().get("workers", {}).values()))

    def run(self, tasks: list[dict], profile: dict, fn: Callable = process_input) -> Iterator[dict]:
        from distributed import as_completed

        if not tasks:
            return
        # one object under a key of its own: a dict given to scatter is scattered value by value
        # under its own keys ('imu', 'mag', ...), the same in every run, and the release of one
        # run's futures then deleted the next run's data ("lost dependencies": every input failed)
        [prof] = self.client.scatter([profile], broadcast=True, hash=False)
        futures = {self.client.submit(fn, t, prof, pure=False, key=f"gins-batch-{t['key']}"): t
                   for t in tasks}
        for fut in as_completed(futures, loop=self.client.loop):
            t = futures[fut]
            try:
                yield fut.result()
            except Exception as exc:  # KilledWorker, a lost connection: this input fails, the rest go on
                yield _failed(t, f"{DIED}: {type(exc).__name__}: {exc}")
            fut.release()

    def close(self) -> None:
        if self._own:
            self.client.close()
            if self._cluster is not None:
                self._cluster.close()


def _check_reachable(address: str, timeout: float = 10.0) -> None:
    """Refuse a scheduler address that is malformed or where nothing listens, before a ``Client``
    is made: a client that fails to connect is left half-built, and its clean-up at exit waits
    60 s (and, after a local cluster in the same process, its start can fail on an assertion)."""
    import socket

    from distributed.comm import get_address_host_port

    try:
        host, port = get_address_host_port(address)
    except (ValueError, TypeError) as exc:   # distributed's own address parsing
        raise InputError(f"--dask {address}: not a scheduler address such as tcp://host:8786 or "
                         f"local:N ({exc})") from None
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise InputError(f"--dask {address}: cannot reach the scheduler ({exc})") from None


def make(jobs: int | None, dask: str | None, cpu_count: Callable[[], int | None]) -> Inline | Pool | Dask:
    """The executor for ``-j`` / ``--dask``."""
    if dask:
        return Dask(dask)
    jobs = jobs or cpu_count() or 1
    return Inline() if jobs == 1 else Pool(jobs)
