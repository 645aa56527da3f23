"""Where the fleet jobs (``batch``, ``montecarlo``) run their tasks: Ray, or plain processes.

* ``ray`` with an address: an existing Ray cluster (``ray.init(address=...)``: ``HOST:PORT`` of
  its head, or ``ray://HOST:10001`` through Ray Client). Each task carries everything it needs
  (gains text, model, scenario); only the bags' own paths must be readable from the workers.
* ``ray`` without an address: Ray started on this machine for the job and stopped after it,
  bound to 127.0.0.1 (no dashboard, no usage reporting), ``workers`` CPUs.
* ``processes``: the standard library's process pool (spawned processes) on this machine: no
  start-up cost beyond the processes themselves, for small jobs.
* ``auto`` (default): ``ray`` when an address is given, else ``processes`` for fewer than
  ``RAY_MIN_TASKS`` tasks and ``ray`` from there on (docs/fleet.md has the measured start-up
  costs this rule comes from).

Every task function is a plain module-level function of one argument that never raises for
bad input (it returns its error in its result); an exception that escapes it (a worker that
died) is returned as ``TaskFailure`` in its place, so one lost task never stops the rest.
"""
from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

from ..errors import ParameterError

RAY_MIN_TASKS = 16  # below this, a local job runs on plain processes (Ray's start-up would dominate)
ENGINES = ("auto", "ray", "processes")
# one BLAS thread per worker: the tasks are many small matrix products, and threads per task
# oversubscribe the cores (measured: a stack of small expm 10-40x slower with OpenBLAS threads)
_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass
class TaskFailure:
    """A task whose worker failed (crashed, was killed, or raised): ``error`` says how."""

    error: str


@dataclass
class EngineInfo:
    """How a job ran: ``engine`` ("ray" or "processes"), ``address`` (the cluster's, or
    "local"), ``workers`` (CPUs used), ``startup_seconds`` (until the engine could take tasks)."""

    engine: str
    address: str
    workers: int
    startup_seconds: float


def choose_engine(engine: str, address: str | None, n_tasks: int) -> str:
    """The engine ``auto`` stands for (see the module docstring); checks the arguments."""
    if engine not in ENGINES:
        raise ParameterError(f"unknown engine {engine!r}, known: {list(ENGINES)}", "--engine")
    if address and engine == "processes":
        raise ParameterError("--ray ADDRESS sends the work to a Ray cluster: it needs --engine ray or auto", "--engine")
    if engine != "auto":
        return engine
    return "ray" if address or n_tasks >= RAY_MIN_TASKS else "processes"


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)))


def run_tasks(fn: Callable[[Any], Any], tasks: Sequence[Any], engine: str = "auto", address: str | None = None,
              workers: int | None = None, info: list | None = None) -> Iterator[tuple[int, Any]]:
    """Run ``fn(task)`` for every task; yields ``(index, result)`` as they finish (any order).

    Parameters
    ----------
    fn : callable
        A module-level function (importable by the workers).
    tasks : sequence
        Its arguments (picklable).
    engine : {"auto", "ray", "processes"}
    address : str, optional
        A Ray cluster's address (``--ray``).
    workers : int, optional
        Parallel tasks on this machine (default: its cores); for a cluster, the cluster decides.
    info : list, optional
        Receives one ``EngineInfo`` once the engine is up.

    Yields
    ------
    (int, object)
        The task's index and ``fn``'s result, or ``TaskFailure``.
    """
    if workers is not None and workers < 1:
        raise ParameterError(f"must be >= 1, got {workers}", "--workers")
    if not tasks:
        return
    kind = choose_engine(engine, address, len(tasks))
    n = workers or default_workers()
    if kind == "processes":
        yield from _run_processes(fn, tasks, n, info)
    else:
        yield from _run_ray(fn, tasks, address, n, info)


def _run_processes(fn, tasks, n, info) -> Iterator[tuple[int, Any]]:
    import concurrent.futures as cf
    import multiprocessing as mp

    t0 = time.perf_counter()
    saved = {k: os.environ.get(k) for k in _THREAD_ENV}
    os.environ.update(_THREAD_ENV)  # inherited by the spawned workers (this process's BLAS is loaded already)
    try:
        with cf.ProcessPoolExecutor(max_workers=min(n, len(tasks)), mp_context=mp.get_context("spawn")) as pool:
            futs = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
            if info is not None:
                info.append(EngineInfo("processes", "local", min(n, len(tasks)), time.perf_counter() - t0))
            for fut in cf.as_completed(futs):
                try:
                    yield futs[fut], fut.result()
                except Exception as exc:  # a worker that died: its task fails, the rest go on
                    yield futs[fut], TaskFailure(f"worker failed: {type(exc).__name__}: {exc}")
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def ray_init(address: str | None, workers: int) -> tuple[str, str | None]:
    """Connect to a cluster (``address``) or start Ray on this machine bound to 127.0.0.1;
    returns the address and the local session folder to remove after ``ray.shutdown()`` (None
    for a cluster). Ray's usage reporting is switched off either way; a local start gets an
    authentication token of its own (in the environment, not ~/.ray) unless one is set."""
    import secrets

    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"  # no usage report leaves this machine
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - ray is a declared dependency
        raise ParameterError(f"Ray is not installed ({exc})", "--engine") from None
    kw: dict = dict(log_to_driver=False, logging_level="ERROR", runtime_env={"env_vars": dict(_THREAD_ENV)})
    try:
        if address:
            _reachable(address)
            ray.init(address=address, **kw)
            return address, None
        if not (os.environ.get("RAY_AUTH_TOKEN") or os.environ.get("RAY_AUTH_TOKEN_PATH")):
            os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)  # this job's cluster only
        tmp = tempfile.mkdtemp(prefix="apo_ray_", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
        ctx = ray.init(num_cpus=workers, _node_ip_address="127.0.0.1", include_dashboard=False, _temp_dir=tmp, **kw)
        return str(getattr(ctx, "address_info", {}).get("gcs_address", "local")), tmp
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ParameterError(f"cannot reach the Ray cluster at {address!r}: {' '.join(str(exc).split())[:300]}"
                             if address else f"cannot start Ray on this machine: {' '.join(str(exc).split())[:300]}",
                             "--ray") from None


def _reachable(address: str, timeout: float = 5.0) -> None:
    """A HOST:PORT address must answer a TCP connection within ``timeout`` s (else Ray's own
    connection retries take minutes to fail); ray:// and 'auto' are left to Ray."""
    import socket

    if "://" in address or ":" not in address:
        return
    host, _, port = address.rpartition(":")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except (OSError, ValueError) as exc:
        raise ParameterError(f"no Ray cluster answers at {address} ({exc})", "--ray") from None


def _run_ray(fn, tasks, address, n, info) -> Iterator[tuple[int, Any]]:
    import ray

    t0 = time.perf_counter()
    started_here = not ray.is_initialized()
    where, tmp = ray_init(address, n) if started_here else (address or "local", None)
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(fn)
        cpus = int(ray.cluster_resources().get("CPU", n))
        if info is not None:
            info.append(EngineInfo("ray", where, cpus, time.perf_counter() - t0))
        refs = {remote.remote(t): i for i, t in enumerate(tasks)}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                try:
                    yield refs[ref], ray.get(ref)
                except Exception as exc:  # the worker died or the task raised: this task only
                    yield refs[ref], TaskFailure(f"worker failed: {type(exc).__name__}: "
                                                 f"{' '.join(str(exc).split())[:300]}")
    finally:
        if started_here:
            ray.shutdown()
        if tmp:
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)


def probe(_: Any) -> int:
    """A task that does nothing but say which process ran it (start-up cost measurements)."""
    return os.getpid()
