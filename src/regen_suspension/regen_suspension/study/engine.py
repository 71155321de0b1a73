r"""The studies' engine: Dask distributed, on this machine or on a cluster.

Every study (``sweep``, ``optimise``, ``harvest``, ``control``) sends its runs to one
:class:`Engine`. By default it embeds a ``LocalCluster`` sized to the machine: one
single-threaded worker process per usable core (the closed loop holds the GIL between
its compiled kernels), its scheduler, workers and dashboard listening on 127.0.0.1 only,
nothing to start, gone when the study ends. ``--scheduler tcp://HOST:8786`` sends the same
study to a cluster that is already running. Either way the study's process keeps the
results (the journal, the Parquet and CSV rows, the figures): workers only compute, and
need no shared file system.

Workers run the pure closed loop: no rclpy, no DDS (the worker processes are spawned,
not forked, so nothing of a ROS context is inherited). Each worker loads the compiled
kernels from the install's numba cache when it starts (about 0.4 s), before its first task.

Running on several machines
---------------------------

Every machine needs the same workspace: this repository's ``.venv`` (``source
scripts/env.sh`` creates it from the pinned ``requirements.txt``) and its colcon
``install/``, at the same versions. On the machine that schedules (any of them)::

    source scripts/env.sh
    dask scheduler --host 10.0.0.1 --port 8786 --dashboard-address 10.0.0.1:8787

(``--host`` an address of the cluster's private network; the scheduler has no
authentication, so keep it off public networks or use Dask's TLS security.) On every
machine that computes, one single-threaded worker process per core::

    source scripts/env.sh
    dask worker tcp://10.0.0.1:8786 --nworkers auto --nthreads 1

Then, from any machine that reaches the scheduler::

    study sweep --spec config/sweep_example.yaml --out results/sweep \
        --scheduler tcp://10.0.0.1:8786

On SLURM or PBS
---------------

``dask-jobqueue`` (not a dependency of the project: ``pip install dask-jobqueue==0.9.0``
into the workspace's ``.venv`` on the login node) submits the workers as batch jobs and
keeps the scheduler on the login node. A script to keep running while the studies use it::

    from dask_jobqueue import SLURMCluster   # or PBSCluster (queue=, resource_spec=)

    cluster = SLURMCluster(
        cores=32, processes=32, memory="64GB", walltime="04:00:00",
        account="my_project", queue="compute",
        job_script_prologue=["source /path/to/workspace/scripts/env.sh"],
        scheduler_options={"host": "LOGIN_NODE_ADDRESS", "port": 8786},
    )
    cluster.scale(jobs=2)                    # 2 nodes × 32 workers: 64 cores
    print(cluster.scheduler_address)
    input("workers are up; press Enter to stop them\n")

and ``study sweep ... --scheduler tcp://LOGIN_NODE_ADDRESS:8786`` on the login node. Without
dask-jobqueue, a batch job that runs ``dask scheduler --scheduler-file $HOME/sched.json``
on its first task and ``dask worker --scheduler-file $HOME/sched.json --nthreads 1`` on
the others (``srun``, or ``mpirun`` under PBS) does the same.
"""

from __future__ import annotations

import collections
import contextlib
import itertools
import logging
import os
import socket
import statistics
import sys
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any, TypeVar

import dask
from distributed.diagnostics.plugin import WorkerPlugin

from regen_suspension.study.progress import Progress

T = TypeVar("T")
R = TypeVar("R")

LOOPBACK = "127.0.0.1"
DEFAULT_DASHBOARD_PORT = 8787
"""The dashboard's port on 127.0.0.1 when it is free (another free port otherwise)."""
EMBEDDED_CONFIG: dict[str, Any] = {
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "500ms",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}
"""Dask settings of the embedded cluster, for workers that run short Python-bound cells
and keep no data:

* Dask's nanny starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536``, against the
  fragmentation of workers that hold data. That also stops glibc from raising its mmap
  threshold, so each of a cell's large arrays is a fresh mapping: four times the page
  faults and about 5 % more CPU per cell (measured: 2056 against 8946 minor faults, 0.213
  against 0.223 s, for a 60 s cell). Unset here.
* The statistical profiler samples the working thread every 10 ms (and fills the
  dashboard's Profile page): off.
* The event-loop health tick (20 ms), the system monitor (500 ms) and the memory monitor
  (100 ms) run less often: an idle embedded cluster then costs about 1 % of a core in this
  process and 0.4 % in each worker instead of 3 % and 2 % (2 workers, 5 s idle).

A ``--scheduler`` cluster keeps its own settings; in the environment of ``dask worker``,
``DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON__MALLOC_TRIM_THRESHOLD_=None``,
``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False`` and
``DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL=500ms`` do the same there."""
CONNECT_TIMEOUT_S = 20.0
"""How long to try to reach an existing scheduler (s)."""


TASK_TARGET_S = 1.0
"""About how long one task should keep a worker busy (s). Dask costs a few ms of CPU per
task in the scheduler's process and in the worker (measured here: 2-4 ms each for a task
that does nothing), which is several per cent of a 60 s cell (a quarter of a second), so
short items go several to a task; an item that takes longer goes alone."""
PACE_ITEMS = 32
"""The last items whose times set the pace of the chunks."""
THREADS_REFRESH_S = 1.0
"""How often the engine asks the scheduler how many threads it has while it feeds (s)."""


def chunk_size(seconds: Sequence[float], left: int, threads: int) -> int:
    """How many of ``left`` items the next task takes.

    Args:
        seconds: The times of the latest items (s); none yet: one item per task.
        left: Items not sent yet.
        threads: Threads of the cluster.
    """
    if not seconds or left <= 0:
        return 1 if left > 0 else 0
    pace = statistics.median(seconds)
    want = left if pace <= 0.0 else max(1, int(TASK_TARGET_S / pace))
    share = max(1, left // (2 * max(threads, 1)))  # the tail: every thread busy
    return min(want, share, left)


def run_chunk(job: tuple[Callable[[T], R], Sequence[T]]) -> list[tuple[R, float]]:
    """The engine's task: ``fn`` on each item of a chunk, [(result, wall time (s))]."""
    fn, items = job
    out = []
    for item in items:
        start = time.perf_counter()
        result = fn(item)
        out.append((result, time.perf_counter() - start))
    return out


class EngineError(RuntimeError):
    """The engine could not start or reach its cluster (the message says why)."""


@dataclass(frozen=True)
class TaskLost:
    """A task whose worker died (or was lost) before it returned; ``error`` says how."""

    error: str


def usable_cores() -> int:
    """The cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _free_port(port: int) -> int:
    """``port`` if nothing listens on it on 127.0.0.1, else 0 (any free port)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((LOOPBACK, port))
        except OSError:
            return 0
    return port


class WarmWorker(WorkerPlugin):
    """Worker plugin: load the compiled kernels on every worker before its first task.

    A one-block closed loop and its figures call every kernel and filter once, so each
    loads from the install's numba cache (compiling only if the cache is cold) when the
    worker starts, not in its first cell.
    """

    name = "regen-suspension-warm"

    def setup(self, worker: Any) -> None:
        """Warm this worker (:func:`regen_suspension.study.evaluate.warm`)."""
        del worker
        from regen_suspension.study.evaluate import warm

        warm()


class _ClosesOnExit:
    """``with`` support for something with ``close()``."""

    def close(self) -> None:
        """Release what it holds."""

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class Engine(_ClosesOnExit):
    """A Dask client on an embedded loopback ``LocalCluster`` or on an existing scheduler.

    Use it as a context manager; the cluster it embeds ends with it.

    Args:
        scheduler: Address of a running scheduler (``tcp://HOST:8786``), or None for an
            embedded cluster.
        workers: Worker processes of the embedded cluster (default: the usable cores).
        dashboard_port: Port of the embedded cluster's dashboard on 127.0.0.1 (another
            free one if it is taken; 0: any free one; None: no dashboard).
        echo: Where the engine says what it started (default: stderr).
        connect_timeout_s: How long to try to reach ``scheduler`` (s).
    """

    def __init__(
        self,
        scheduler: str | None = None,
        workers: int | None = None,
        dashboard_port: int | None = DEFAULT_DASHBOARD_PORT,
        echo: Callable[[str], None] | None = None,
        connect_timeout_s: float = CONNECT_TIMEOUT_S,
    ) -> None:
        if workers is not None and (isinstance(workers, bool) or workers < 1):
            raise EngineError(f"workers must be an integer >= 1, got {workers!r}")
        if scheduler is not None and workers is not None:
            raise EngineError("--workers sizes the embedded cluster; a --scheduler has its own")
        self.scheduler = scheduler
        self.workers = workers if workers is not None else usable_cores()
        self.dashboard_port = dashboard_port
        self.echo = echo if echo is not None else _to_stderr
        self.connect_timeout_s = connect_timeout_s
        self.client: Any = None
        self.cluster: Any = None
        self._keys = itertools.count()
        self._key_prefix = uuid.uuid4().hex[:8]  # keys are global on a shared scheduler

    # ------------------------------------------------------------------ life cycle

    def __enter__(self) -> Engine:
        self.start()
        return self

    def start(self) -> None:
        """Start the embedded cluster, or connect to the scheduler; warm the workers.

        Raises:
            EngineError: the cluster does not start, the scheduler is not reachable, or
                its workers cannot load the project.
        """
        if self.client is not None:
            return
        from distributed import Client, LocalCluster

        if self.scheduler is not None:
            try:
                self.client = Client(self.scheduler, timeout=self.connect_timeout_s)
            except (OSError, TimeoutError, ValueError) as exc:
                raise EngineError(
                    f"cannot reach the Dask scheduler at {self.scheduler}: {exc}"
                ) from None
        else:
            dash = None
            if self.dashboard_port is not None:
                dash = f"{LOOPBACK}:{_free_port(self.dashboard_port)}"
            try:
                with dask.config.set(EMBEDDED_CONFIG):
                    self.cluster = self._local_cluster(LocalCluster, dash)
            except Exception as exc:
                raise EngineError(
                    f"the local Dask cluster did not start ({type(exc).__name__}: {exc}); "
                    "its workers are spawned processes, so a script of yours that starts a "
                    "study must do it under `if __name__ == '__main__':`"
                ) from None
            self.client = Client(self.cluster)
        try:
            self.client.register_plugin(WarmWorker())
        except Exception as exc:
            self.close()
            raise EngineError(
                f"the workers cannot run the closed loop ({type(exc).__name__}: {exc}); every "
                "worker needs this workspace (source scripts/env.sh before `dask worker`)"
            ) from None
        self.echo(f"engine: {self.describe()}")
        if self.nthreads() == 0:
            self.echo("engine: the cluster has no workers yet; the cells wait for them")
        if self.dashboard_link:
            self.echo(f"engine: dashboard at {self.dashboard_link}")

    def _local_cluster(self, cls: Any, dashboard: str | None) -> Any:
        """The embedded cluster: everything on 127.0.0.1, one thread per worker process."""
        # Without a dashboard the scheduler still serves HTTP (health, metrics): on a free
        # loopback port, not on 8787.
        http = {} if dashboard else {"dashboard_address": f"{LOOPBACK}:0"}
        return cls(
            n_workers=self.workers,
            threads_per_worker=1,
            processes=True,
            host=LOOPBACK,
            scheduler_port=0,
            dashboard_address=dashboard,
            worker_dashboard_address=None,
            # A worker's heartbeat racing the scheduler's close logs a traceback; a task's own
            # errors come back as results (and a dead worker as a lost task) anyway.
            silence_logs=logging.CRITICAL,
            scheduler_kwargs=http,
        )

    def close(self) -> None:
        """Close the client and the embedded cluster (idempotent)."""
        client, cluster = self.client, self.cluster
        self.client = self.cluster = None
        for part in (client, cluster):
            if part is not None:
                with contextlib.suppress(Exception):
                    part.close()

    # ------------------------------------------------------------------ facts

    @property
    def dashboard_link(self) -> str | None:
        """The dashboard's address, or None without one."""
        if self.client is None:
            return None
        try:
            link = self.client.dashboard_link
        except Exception:
            return None
        return str(link) if link else None

    def nthreads(self) -> int:
        """Threads over all workers now connected (one per embedded worker)."""
        if self.client is None:
            return 0
        return int(sum(self.client.nthreads().values()))

    def describe(self) -> str:
        """``2 local workers (1 thread each) on tcp://127.0.0.1:PORT`` or the cluster's."""
        assert self.client is not None
        address = self.client.scheduler.address
        if self.cluster is not None:
            return f"{self.workers} local worker(s), 1 thread each, scheduler {address}"
        n = len(self.client.nthreads())
        return f"cluster at {address}: {n} worker(s), {self.nthreads()} thread(s)"

    def worker_pids(self) -> dict[str, int]:
        """{worker address: pid} of the connected workers."""
        assert self.client is not None
        return dict(self.client.run(os.getpid))

    # ------------------------------------------------------------------ work

    def stream(
        self, fn: Callable[[T], R], items: Sequence[T], label: str = "task"
    ) -> Iterator[tuple[int, R | TaskLost]]:
        """Run ``fn`` on every item; yield (index, result) as the results come.

        Items go to the workers in chunks, one Dask task each: one item per task at first,
        then as many as take about :data:`TASK_TARGET_S` at the pace measured so far, fewer
        towards the end so that every thread stays busy. At most about twice as many tasks
        as the cluster has threads are out at once, so a large study does not flood the
        scheduler, and a study that stops loses only the items of those. A task whose
        worker dies is retried by Dask on another worker and, after that fails too, yields
        a :class:`TaskLost` for each of its items; an exception ``fn`` raises is re-raised.
        """
        from distributed import as_completed
        from distributed.client import FutureCancelledError
        from distributed.scheduler import KilledWorker

        assert self.client is not None, "start the engine first"
        todo = collections.deque(range(len(items)))
        pending: dict[Any, list[int]] = {}
        done = as_completed()
        seconds: collections.deque[float] = collections.deque(maxlen=PACE_ITEMS)
        threads, asked = self.nthreads(), time.monotonic()

        def feed() -> None:
            nonlocal threads, asked
            if time.monotonic() - asked > THREADS_REFRESH_S:  # workers may join or leave
                threads, asked = self.nthreads(), time.monotonic()
            window = max(4, 2 * threads)
            while len(pending) < window and todo:
                size = chunk_size(list(seconds), len(todo), threads)
                chunk = [todo.popleft() for _ in range(size)]
                fut = self.client.submit(
                    run_chunk,
                    (fn, [items[i] for i in chunk]),
                    key=f"{label}-{self._key_prefix}-{next(self._keys)}",
                    pure=False,
                )
                pending[fut] = chunk
                done.add(fut)

        feed()
        try:
            for fut in done:
                chunk = pending.pop(fut)
                try:
                    pairs: list[tuple[R, float]] = fut.result()
                    results: list[R | TaskLost] = [r for r, _ in pairs]
                    seconds.extend(t for _, t in pairs)
                except (KilledWorker, FutureCancelledError) as exc:
                    lost = TaskLost(f"worker lost ({type(exc).__name__}): {exc}"[:400])
                    results = [lost] * len(chunk)
                fut.release()
                feed()
                yield from zip(chunk, results, strict=True)
        finally:
            for fut in pending:
                fut.cancel()

    def map(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        label: str = "task",
        progress: Progress | None = None,
        describe: Callable[[T], str] | None = None,
    ) -> list[R]:
        """``[fn(item) for item in items]`` on the cluster, in order.

        Raises:
            EngineError: a task's worker died (twice).
            Exception: whatever ``fn`` raised, for the first item that raised.
        """
        out: dict[int, R] = {}
        if progress is not None:
            progress.begin()
        for i, result in self.stream(fn, items, label):
            if isinstance(result, TaskLost):
                raise EngineError(f"{label} {i}: {result.error}")
            out[i] = result
            if progress is not None:
                progress.step(describe(items[i]) if describe else "")
        return [out[i] for i in range(len(items))]


class LazyEngine(_ClosesOnExit):
    """The engine a study uses: the one it is given, or one it starts when first needed.

    Args:
        engine: A started engine to use (not closed here), or None.
        scheduler: ``--scheduler`` for an engine started here.
        workers: ``--workers`` for an engine started here.
    """

    def __init__(
        self,
        engine: Engine | None = None,
        scheduler: str | None = None,
        workers: int | None = None,
    ) -> None:
        self._given = engine
        self._own: Engine | None = None
        self.scheduler = scheduler
        self.workers = workers

    def get(self) -> Engine:
        """The engine, started."""
        if self._given is not None:
            return self._given
        if self._own is None:
            self._own = Engine(scheduler=self.scheduler, workers=self.workers)
            try:
                self._own.start()
            except BaseException:
                self._own = None
                raise
        return self._own

    @property
    def used(self) -> Engine | None:
        """The engine if one ran, else None."""
        return self._given or self._own

    def close(self) -> None:
        """Close the engine started here."""
        if self._own is not None:
            self._own.close()

    def __enter__(self) -> LazyEngine:
        return self


def _to_stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def engine_arguments(parser: Any, workers_help: str | None = None) -> None:
    """Add ``--scheduler`` and ``--workers`` to a study's (sub)parser."""
    from regen_suspension.cli import positive_count  # here: workers import this module

    parser.add_argument(
        "--scheduler",
        metavar="tcp://HOST:8786",
        help="run on this existing Dask scheduler (default: an embedded cluster on this "
        "machine, listening on 127.0.0.1 only)",
    )
    parser.add_argument(
        "--workers",
        type=positive_count,
        default=None,
        help=workers_help
        or f"worker processes of the embedded cluster (default: the usable cores, "
        f"{usable_cores()} here)",
    )
