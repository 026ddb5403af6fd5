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

import multiprocessing
import os
import signal
import sys
from abc import abstractmethod
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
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


def _run_in_worker(args: tuple[Any, ...]) -> BatchResult:
    w_in, w_out, trials, rules = args
    if _WORKER is None:
        raise InvalidArgument("worker process was not initialised")
    return _WORKER.run_rules(w_in, w_out, trials, rules)


def _chunks(n: int, parts: int) -> list[np.ndarray]:
    return [c for c in np.array_split(np.arange(n), parts) if len(c)]


class _SplitBackend(RolloutBackend):
    """Cuts a batch into one contiguous chunk per worker and concatenates the results."""

    workers: int

    @abstractmethod
    def _map(self, jobs: list[tuple[Any, ...]]) -> list[BatchResult]:
        """Run the chunk jobs in order on the workers."""

    def run_rules(
        self, w_in: npt.ArrayLike, w_out: npt.ArrayLike, trials: TrialBatch, rules: ReachRules
    ) -> BatchResult:
        """Network *i* on trial *i* (or one network on all), split over the workers."""
        n = len(trials)
        wi, wo = check_networks(w_in, w_out, n)
        jobs = [(wi[rows], wo[rows], trials.take(rows), rules) for rows in _chunks(n, self.workers)]
        if not jobs:  # an empty batch (e.g. no trial reached the secondary): one empty job
            jobs = [(wi, wo, trials, rules)]
        return BatchResult.concatenate(self._map(jobs))


class ProcessBackend(_SplitBackend):
    """Batched rollouts on ``workers`` local worker processes.

    Args:
        robot: The arm (its URDF path is sent to the workers).
        scenes: Scenes indexed by placement (the 12 paper scenes if omitted).
        workers: Number of worker processes (>= 1).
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
        # "spawn": a forked child would inherit BLAS threads and python-fcl state.
        context = multiprocessing.get_context("spawn")
        self._pool = ProcessPoolExecutor(
            workers, mp_context=context, initializer=_init_worker, initargs=(spec, os.getpid())
        )

    def _map(self, jobs: list[tuple[Any, ...]]) -> list[BatchResult]:
        from concurrent.futures.process import BrokenProcessPool

        try:
            return list(self._pool.map(_run_in_worker, jobs))
        except BrokenProcessPool as exc:
            raise WorkerLost(f"a worker process died ({exc})") from exc

    def close(self) -> None:
        """Stop the worker processes."""
        self._pool.shutdown(wait=True, cancel_futures=True)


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


class RayBackend(_SplitBackend):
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

    def _map(self, jobs: list[tuple[Any, ...]]) -> list[BatchResult]:
        futures = [
            self._actors[i % len(self._actors)].run.remote(job) for i, job in enumerate(jobs)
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

    def run(self, job: tuple[Any, ...]) -> BatchResult:
        w_in, w_out, trials, rules = job
        return self.backend.run_rules(w_in, w_out, trials, rules)


__all__ = ["ProcessBackend", "RayBackend", "WorkerSpec", "die_with_parent", "start_ray"]
