"""Rollouts on other processes: a local process pool, or a Ray cluster.

Why: a SANE generation is 200 independent trials plus 50 test trials; splitting them over
workers scales evolution past one core and past one machine. Back-ends hold python-fcl objects,
which cannot be pickled, so every worker builds its own :class:`BatchedBackend` from a small
picklable spec (the URDF path and the scenes). A batch is cut into contiguous chunks, one per
worker, and the results are concatenated in order. The batched back-end's results do not depend
on the batch size, so every back-end returns exactly what :class:`SerialBackend` returns, and an
evolution gives the same history bit for bit whichever back-end runs it.

Running on a real Ray cluster: start it (``ray start --head`` on one machine, ``ray start
--address=HEAD:6379`` on the others, each with oscar_kit installed at the same version), then
``oscar-kit evolve ... --ray-address HEAD:6379`` (or ``auto`` on a cluster node). Without an
address (``--ray-address local``) a local Ray instance (no dashboard, ``workers`` CPUs) is
started and stopped by the back-end. Ray binds its servers to the machine's node address and
ignores a 127.0.0.1 node address on Linux (ray-project/ray#26293); to keep a local instance on
the loopback interface only, run it in a network namespace (``unshare -n``), as the tests do.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
from abc import abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
import numpy.typing as npt

from oscar_kit.errors import DependencyNotInstalled, InvalidArgument, WorkerLost
from oscar_kit.reach.results import BatchResult
from oscar_kit.reach.rules import ReachRules
from oscar_kit.robot import Oscar6
from oscar_kit.rollout.base import RolloutBackend, TrialBatch, check_networks
from oscar_kit.rollout.batched import BatchedBackend
from oscar_kit.scene import Scene


@dataclass(frozen=True)
class WorkerSpec:
    """What a worker needs to build its own back-end (picklable)."""

    urdf_path: str
    scenes: tuple[Scene, ...] | None

    def build(self) -> BatchedBackend:
        """A batched back-end for this spec."""
        scenes = None if self.scenes is None else list(self.scenes)
        return BatchedBackend(Oscar6(self.urdf_path), scenes)


_WORKER: BatchedBackend | None = None
#: Smallest batch the process back-end splits (e.g. a generation's 100 test and validation
#: trials of the paper's recipe run in the parent: sending them costs more than it saves).
MIN_SPLIT_TRIALS = 256
#: How often a lost Ray worker is restarted and its job retried.
MAX_RETRIES = 3
_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """Make this worker process end when its parent does, on any signal, even SIGKILL.

    On Linux the kernel sends the worker SIGKILL when the parent thread dies
    (``prctl(PR_SET_PDEATHSIG)``); if the parent is already gone, the worker exits now. A pool
    whose parent was killed would otherwise live on, re-parented to pid 1, and keep
    multiprocessing's resource tracker alive with it. Elsewhere this does nothing.
    """
    if sys.platform.startswith("linux"):
        import ctypes
        import ctypes.util

        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(1)


def _init_worker(spec: WorkerSpec, parent_pid: int) -> None:
    global _WORKER
    die_with_parent(parent_pid)
    # The parent decides about interrupts: a Ctrl-C reaches the whole process group, and a
    # worker that died of it would break the pool before the parent can write its checkpoint.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER = spec.build()


def _run_job(backend: BatchedBackend, w_in: Any, w_out: Any, trials: Any, rules: Any) -> Any:
    return backend.run_rules(w_in, w_out, trials, rules)


def _call_in_worker(call: tuple[Callable[..., Any], tuple[Any, ...]]) -> Any:
    function, args = call
    if _WORKER is None:
        raise InvalidArgument("worker process was not initialised")
    return function(_WORKER, *args)


def _chunks(n: int, parts: int) -> list[np.ndarray]:
    return [c for c in np.array_split(np.arange(n), parts) if len(c)]


class SplitBackend(RolloutBackend):
    """Cuts a batch into one contiguous chunk per worker and concatenates the results.

    :meth:`call` runs any module-level function on the workers, with the worker's own
    :class:`BatchedBackend` as its first argument: an evolution run draws its trials there,
    not only runs them.
    """

    workers: int

    @abstractmethod
    def call(self, function: Callable[..., Any], jobs: Sequence[tuple[Any, ...]]) -> list[Any]:
        """``function(worker_backend, *job)`` for each job, spread over the workers; the
        results in job order. ``function`` and the jobs must be picklable."""

    def _map(self, jobs: list[tuple[Any, ...]]) -> list[BatchResult]:
        return self.call(_run_job, jobs)

    def parallelism(self) -> int:
        """How many jobs :meth:`call` can run at once now (split a batch in as many)."""
        return self.workers

    def run_rules(
        self, w_in: npt.ArrayLike, w_out: npt.ArrayLike, trials: TrialBatch, rules: ReachRules
    ) -> BatchResult:
        """Network *i* on trial *i* (or one network on all), split over the workers."""
        n = len(trials)
        wi, wo = check_networks(w_in, w_out, n, rules.sensors.n_inputs)
        jobs = [(wi[rows], wo[rows], trials.take(rows), rules) for rows in _chunks(n, self.workers)]
        if not jobs:  # an empty batch (e.g. no trial reached the secondary): one empty job
            jobs = [(wi, wo, trials, rules)]
        return BatchResult.concatenate(self._map(jobs))


def _serve(spec: WorkerSpec, parent_pid: int, conn: Connection) -> None:
    """A worker process: build the back-end, say so, then run jobs until told to stop."""
    _init_worker(spec, parent_pid)
    conn.send(("ready", os.getpid()))
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        try:
            conn.send(("ok", _call_in_worker(message)))
        except Exception as exc:  # the job's own error, re-raised in the parent
            conn.send(("error", exc))


class _Worker:
    """One worker process and its end of the pipe."""

    def __init__(self, context: Any, spec: WorkerSpec) -> None:
        self.conn, child = context.Pipe(duplex=True)
        self.process = context.Process(target=_serve, args=(spec, os.getpid(), child), daemon=True)
        self.process.start()
        child.close()
        self.ready = False
        #: Whether a job sent with :meth:`ProcessBackend.submit` is still out.
        self.busy = False

    def is_ready(self, timeout_s: float = 0.0) -> bool:
        """Whether the process has started (waiting at most ``timeout_s`` for it)."""
        if not self.ready and self.conn.poll(timeout_s):
            self._receive()
            self.ready = True
        return self.ready

    def _receive(self) -> Any:
        try:
            kind, value = self.conn.recv()
        except (EOFError, OSError) as exc:
            code = self.process.exitcode
            raise WorkerLost(f"a worker process died (exit code {code})") from exc
        if kind == "error":
            raise value
        return value

    def send(self, function: Callable[..., Any], job: tuple[Any, ...]) -> None:
        try:
            self.conn.send((function, job))
        except (BrokenPipeError, OSError) as exc:
            raise WorkerLost(f"a worker process died (exit code {self.process.exitcode})") from exc

    def result(self) -> Any:
        return self._receive()

    def stop(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.send(None)
        self.process.join(timeout=10)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


class ProcessBackend(SplitBackend):
    """Batched rollouts on ``workers`` local processes: this one and ``workers - 1`` others.

    The calling process runs one chunk of every batch itself while the others run the rest,
    so that ``workers`` processes compute and none waits idle. A job goes to a worker over its
    own pipe, sent from the calling thread (no helper thread has to wait for the GIL that the
    local chunk holds). Until a worker has started (importing the toolkit and loading the
    compiled move takes a second or two), this process runs its chunks; the results are the
    same whoever computes a chunk.

    Args:
        robot: The arm (its URDF path is sent to the workers).
        scenes: Scenes indexed by placement (the 12 paper scenes if omitted).
        workers: Number of processes that compute (>= 1; 1: this one only).
    """

    name = "processes"

    def __init__(
        self, robot: Oscar6 | None = None, scenes: Sequence[Scene] | None = None, workers: int = 2
    ) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise InvalidArgument(f"workers must be a positive integer, got {workers!r}")
        robot = Oscar6() if robot is None else robot
        self.workers = workers
        spec = WorkerSpec(str(robot.urdf_path), None if scenes is None else tuple(scenes))
        self._local = BatchedBackend(robot, None if scenes is None else list(scenes))
        # "spawn": a forked child would inherit BLAS threads and python-fcl state.
        context = multiprocessing.get_context("spawn")
        self._workers = [_Worker(context, spec) for _ in range(workers - 1)]

    def run_rules(
        self, w_in: npt.ArrayLike, w_out: npt.ArrayLike, trials: TrialBatch, rules: ReachRules
    ) -> BatchResult:
        """Network *i* on trial *i*, split over the processes; a batch of fewer than
        :data:`MIN_SPLIT_TRIALS` trials runs here (sending it would cost more than it saves)."""
        if len(trials) < MIN_SPLIT_TRIALS:
            return self._local.run_rules(w_in, w_out, trials, rules)
        return super().run_rules(w_in, w_out, trials, rules)

    def per_trial_cost(self, rules: ReachRules) -> bool:
        """:meth:`BatchedBackend.per_trial_cost` of this process's back-end."""
        return self._local.per_trial_cost(rules)

    def parallelism(self) -> int:
        """This process and the workers that have started and are not busy."""
        return 1 + sum(1 for w in self._workers if not w.busy and w.is_ready())

    def wait_until_started(self, timeout_s: float = 120.0) -> None:
        """Block until every worker process has started (they start in the background and
        are used as they come; benchmarks and tests wait).

        Raises:
            WorkerLost: A worker died while starting, or did not start in time.
        """
        for worker in self._workers:
            if not worker.is_ready(timeout_s):
                raise WorkerLost(f"a worker process did not start in {timeout_s} s")

    def worker_pids(self) -> list[int]:
        """The process ids of the other processes."""
        return [int(w.process.pid or 0) for w in self._workers]

    def call(self, function: Callable[..., Any], jobs: Sequence[tuple[Any, ...]]) -> list[Any]:
        """See :meth:`SplitBackend.call` (one job of each round runs in this process)."""
        out: list[Any] = [None] * len(jobs)
        todo = list(range(len(jobs)))
        while todo:
            busy = []
            for worker in self._workers:
                if len(todo) > 1 and not worker.busy and worker.is_ready():
                    i = todo.pop(0)
                    worker.send(function, jobs[i])
                    busy.append((i, worker))
            i = todo.pop(0)
            failure: BaseException | None = None
            try:
                out[i] = function(self._local, *jobs[i])
            except BaseException as exc:  # collect the workers' results first (see below)
                failure = exc
            # Every sent job is answered before anything is raised, so that no stale answer
            # is left in a pipe for the next call.
            for j, worker in busy:
                try:
                    out[j] = worker.result()
                except BaseException as exc:
                    failure = failure or exc
            if failure is not None:
                raise failure
        return out

    def submit(
        self, function: Callable[..., Any], job: tuple[Any, ...]
    ) -> Callable[[], Any] | None:
        """Start ``function(worker_backend, *job)`` on a free, started worker and return the
        function that waits for its result; ``None`` if no worker is free (run it here then).
        Until its result is taken, that worker is left out of :meth:`call`."""
        worker = next((w for w in self._workers if not w.busy and w.is_ready()), None)
        if worker is None:
            return None
        worker.send(function, job)
        worker.busy = True

        def result() -> Any:
            try:
                return worker.result()
            finally:
                worker.busy = False

        return result

    def close(self) -> None:
        """Stop the worker processes."""
        for worker in self._workers:
            if worker.busy:  # an answer nobody will take
                with contextlib.suppress(Exception):
                    worker.result()
                worker.busy = False
            worker.stop()
        self._workers = []


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise DependencyNotInstalled(
            "the Ray back-end needs Ray: pip install 'oscar_kit[ray]' (or pip install ray)"
        ) from exc
    return ray


def start_ray(workers: int, address: str | None) -> tuple[Any, bool]:
    """Ray, connected: to ``address`` (``"auto"`` or ``"HOST:PORT"``), or to a local instance
    with ``workers`` CPUs and no dashboard when ``address`` is ``None`` or ``"local"``.

    Returns the ``ray`` module and whether this call started the connection (and so should
    ``ray.shutdown()`` it); an already initialised Ray is used as it is.
    """
    ray = _import_ray()
    if ray.is_initialized():
        return ray, False
    if address is None or address == "local":
        ray.init(
            num_cpus=workers,
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
        )
    else:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
    return ray, True


class RayBackend(SplitBackend):
    """Batched rollouts on Ray actors, one per worker.

    Args:
        robot: The arm (its URDF path is sent to the actors: install oscar_kit on every node).
        scenes: Scenes indexed by placement (the 12 paper scenes if omitted).
        workers: Number of actors.
        address: A running cluster (``"auto"`` or ``"HOST:PORT"``); ``None`` starts a local
            instance with ``workers`` CPUs and no dashboard, stopped by :meth:`close`.
    """

    name = "ray"

    def __init__(
        self,
        robot: Oscar6 | None = None,
        scenes: Sequence[Scene] | None = None,
        workers: int = 2,
        address: str | None = None,
    ) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise InvalidArgument(f"workers must be a positive integer, got {workers!r}")
        robot = Oscar6() if robot is None else robot
        self.workers = workers
        ray, self._owns_ray = start_ray(workers, address)
        spec = WorkerSpec(str(robot.urdf_path), None if scenes is None else tuple(scenes))
        # A worker that dies (a killed process, a lost node) is restarted from the spec and its
        # job retried: a job is a pure function of its arguments, so the retry gives the same
        # result and the evolution the same history. After MAX_RETRIES the run fails with
        # WorkerLost (one line; the evolution writes a checkpoint to resume from).
        actor = ray.remote(num_cpus=1, max_restarts=MAX_RETRIES, max_task_retries=MAX_RETRIES)(
            _RayWorker
        )
        self._actors = [actor.remote(spec) for _ in range(workers)]
        self._ray = ray

    def worker_pids(self) -> list[int]:
        """The process ids of the workers (for monitoring and fault tests)."""
        return [int(pid) for pid in self._ray.get([a.pid.remote() for a in self._actors])]

    def call(self, function: Callable[..., Any], jobs: Sequence[tuple[Any, ...]]) -> list[Any]:
        """See :meth:`SplitBackend.call`."""
        futures = [
            self._actors[i % len(self._actors)].call.remote(function, job)
            for i, job in enumerate(jobs)
        ]
        try:
            return list(self._ray.get(futures))
        except self._ray.exceptions.RayError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise WorkerLost(
                f"a Ray worker failed {MAX_RETRIES + 1} times in a row ({type(exc).__name__}: "
                f"{first[:160]})"
            ) from exc

    def close(self) -> None:
        """Stop the actors, and the local Ray instance if this back-end started it."""
        for actor in self._actors:
            self._ray.kill(actor)
        self._actors = []
        if self._owns_ray:
            self._ray.shutdown()
            self._owns_ray = False


class _RayWorker:
    """A Ray actor holding one batched back-end."""

    def __init__(self, spec: WorkerSpec) -> None:
        self.backend = spec.build()

    def pid(self) -> int:
        return os.getpid()

    def call(self, function: Callable[..., Any], job: tuple[Any, ...]) -> Any:
        return function(self.backend, *job)


__all__ = [
    "ProcessBackend",
    "RayBackend",
    "SplitBackend",
    "WorkerSpec",
    "die_with_parent",
    "start_ray",
]
