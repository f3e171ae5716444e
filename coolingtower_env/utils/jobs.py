"""Resumable job grids: one JSON result file per job, run in local processes or as Ray tasks.

The walk-forward study (:mod:`surrogates.study.grid`) and the controller benchmark
(:mod:`agents.benchmark`) both run a grid of independent jobs that take minutes each and must
survive an interruption. The pattern they share lives here:

- :func:`read_result` reads a job's stored JSON result; a file that does not hold a JSON object
  (damaged or cut short) counts as missing, with a warning naming it, so the job runs again;
- :func:`write_result` stores a result atomically (temporary file + ``os.replace``);
- :func:`store_results` writes each result as it arrives (with a progress bar) and, when jobs
  ran, ``run_info.json`` with their wall time;
- :func:`run_jobs` computes jobs with ``function(job, shared)`` in ``workers`` spawned processes
  (torch on one thread each) or, with ``ray_address``, as Ray tasks of one CPU each, and yields
  ``(job, result)`` as each one ends. ``shared`` is what ``setup()`` returns: built once per
  local worker process (e.g. a data frame read from disk), or once by the parent and put in
  Ray's object store, so Ray workers need no shared disk. The parent writes the result files.
- a local worker whose parent dies (a SIGTERM or SIGKILL to the runner alone) exits within
  :data:`PARENT_POLL_S` instead of running its job on as an orphan;
- a job that raises does not stop the others: its worker returns a :class:`JobFailure` (the error and
  its traceback), :func:`store_results` stores every other result as it ends and then raises
  :class:`JobsFailed` naming each failed job; a rerun computes only those.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import multiprocessing
import os
import threading
import time
import traceback
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, TypeVar

from tqdm.auto import tqdm

from coolingtower_env.utils.files import atomic_write_text

__all__ = ["JobFailure", "JobsFailed", "read_result", "run_jobs", "store_results", "write_result"]

Job = TypeVar("Job")


def read_result(path: Path) -> dict[str, Any] | None:
    """The JSON object stored in ``path``, or None if there is none or it is damaged (with a warning)."""
    if not path.is_file():
        return None
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
        problem = None if isinstance(stored, dict) else f"holds a JSON {type(stored).__name__}, not an object"
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        problem = f"is not valid JSON ({error})"
    if problem is not None:
        warnings.warn(f"{path}: the stored job result {problem}; the job runs again and replaces it",
                      RuntimeWarning, stacklevel=2)
        return None
    return stored


def write_result(path: Path, result: dict[str, Any]) -> None:
    """Store ``result`` as JSON in ``path`` atomically (objects JSON cannot encode become strings)."""
    atomic_write_text(path, json.dumps(result, indent=1, default=str))


@dataclasses.dataclass(frozen=True)
class JobFailure:
    """What a job that raised returns instead of its result: the error (type and message) and its traceback."""

    error: str
    traceback: str


class JobsFailed(RuntimeError):
    """Some jobs raised; every other result was stored. ``failures``: job name -> its :class:`JobFailure`."""

    def __init__(self, label: str, failures: dict[str, JobFailure]) -> None:
        self.failures = failures
        super().__init__(f"{label}: {len(failures)} job(s) failed (the others' results are stored; a rerun computes "
                         "only these): " + "; ".join(f"{name}: {failure.error}" for name, failure in failures.items()))


def _guarded(function: Callable[[Any, Any], dict[str, Any]], job: Any, shared: Any) -> dict[str, Any] | JobFailure:
    """``function(job, shared)``, or the :class:`JobFailure` of the error it raised."""
    try:
        return function(job, shared)
    except Exception as error:  # noqa: BLE001 (reported by store_results, with the job's name)
        return JobFailure(f"{type(error).__name__}: {error}", traceback.format_exc())


# Worker state of a local process: what setup() returned, built once per process.
_SHARED: Any = None
PARENT_POLL_S = 1.0
"""How often a local worker checks that the process that started it is alive [s]."""


def _exit_with_parent(parent_pid: int) -> None:
    """Exit this process once its parent is gone (it is then re-parented, so its parent id changes)."""
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def _init_worker(setup: Callable[[], Any] | None) -> None:
    global _SHARED
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), name="exit-with-parent", daemon=True).start()
    import torch

    torch.set_num_threads(1)
    _SHARED = None if setup is None else setup()


def _run_in_worker(function: Callable[[Any, Any], dict[str, Any]], job: Any) -> dict[str, Any] | JobFailure:
    return _guarded(function, job, _SHARED)


def _run_on_ray_worker(function: Callable[[Any, Any], dict[str, Any]], job: Any,
                       shared: Any) -> dict[str, Any] | JobFailure:
    import torch

    torch.set_num_threads(1)
    return _guarded(function, job, shared)


def _local_results(function: Callable[[Any, Any], dict[str, Any]], jobs: Sequence[Job], workers: int,
                   setup: Callable[[], Any] | None) -> Iterator[tuple[Job, dict[str, Any] | JobFailure]]:
    # spawn: a forked child would inherit the parent's torch/OpenMP thread state
    context = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker,
                                                initargs=(setup,)) as pool:
        futures = {pool.submit(_run_in_worker, function, job): job for job in jobs}
        for future in concurrent.futures.as_completed(futures):
            yield futures[future], future.result()


def _ray_results(function: Callable[[Any, Any], dict[str, Any]], jobs: Sequence[Job], workers: int,
                 setup: Callable[[], Any] | None, address: str) -> Iterator[tuple[Job, dict[str, Any] | JobFailure]]:
    try:
        import ray
    except ImportError as error:
        raise ImportError("ray_address needs Ray: pip install 'coolingtower[ray]'") from error
    if address == "local":
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    else:
        ray.init(address=address, log_to_driver=False)
    try:
        shared = ray.put(None if setup is None else setup())
        task = ray.remote(num_cpus=1)(_run_on_ray_worker)
        pending = {task.remote(function, job, shared): job for job in jobs}
        while pending:
            (ready,), _ = ray.wait(list(pending), num_returns=1)
            yield pending.pop(ready), ray.get(ready)
    finally:
        ray.shutdown()


def run_jobs(function: Callable[[Any, Any], dict[str, Any]], jobs: Sequence[Job], *, workers: int,
             ray_address: str | None = None,
             setup: Callable[[], Any] | None = None) -> Iterator[tuple[Job, dict[str, Any] | JobFailure]]:
    """``(job, function(job, setup()))`` for each of ``jobs``, in the order they finish (module docstring).

    ``function`` and ``setup`` must be picklable (module-level functions or ``functools.partial`` of
    them). ``ray_address``: ``"local"`` starts a local Ray with ``workers`` CPUs, anything else goes
    to ``ray.init(address=...)`` (``"auto"``, ``"ray://host:10001"``). No jobs: nothing is started.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an int >= 1, got {workers!r}")
    if ray_address is not None and (not isinstance(ray_address, str) or not ray_address):
        raise ValueError(f"ray_address must be a non-empty str or None, got {ray_address!r}")
    if not jobs:
        return iter(())
    if ray_address is not None:
        return _ray_results(function, jobs, workers, setup, ray_address)
    return _local_results(function, jobs, workers, setup)


def store_results(computed: Iterator[tuple[Job, dict[str, Any] | JobFailure]], results: dict[Job, dict[str, Any] | None],
                  path_of: Callable[[Job], Path], out_dir: Path, *, workers: int, ray_address: str | None,
                  label: str, job_wall_s: Callable[[Job, dict[str, Any]], float] | None = None) -> None:
    """Write each ``(job, result)`` of ``computed`` to ``path_of(job)`` and into ``results`` as it ends.

    A :class:`JobFailure` is not written (its job stays None in ``results``); after every job ended and
    ``run_info.json`` is written, :class:`JobsFailed` names the failed jobs.

    ``results`` holds every job of the grid (None for those still to run). When any job ran,
    ``out_dir/run_info.json`` gets the wall seconds of the run (from its first job on), the job
    counts, the executor and, with ``job_wall_s``, each computed job's own wall seconds; a resumed run
    keeps the run_info of the calls before it under ``earlier_calls`` (oldest first), so
    ``all_calls_wall_s`` and ``all_calls_jobs_computed`` sum every call that computed jobs here.
    """
    todo = sum(result is None for result in results.values())
    started = time.perf_counter()
    done: dict[Job, dict[str, Any]] = {}
    failures: dict[str, JobFailure] = {}
    with tqdm(total=len(results), initial=len(results) - todo, desc=label, unit="job") as bar:
        for job, result in computed:
            bar.update(1)
            if isinstance(result, JobFailure):
                failures[getattr(job, "name", str(job))] = result
                tqdm.write(f"{label}: job {getattr(job, 'name', job)} failed: {result.error}")
                continue
            write_result(path_of(job), result)
            results[job] = done[job] = result
    if done:
        run_info = {"wall_s": time.perf_counter() - started, "jobs_computed": len(done), "jobs": len(results),
                    "workers": workers, "executor": "ray" if ray_address is not None else "local process",
                    "note": f"measured by the {label} runner over the jobs it computed"}
        if job_wall_s is not None:
            run_info["job_wall_s"] = {getattr(job, "name", str(job)): job_wall_s(job, result)
                                      for job, result in done.items()}
        earlier = _earlier_calls(Path(out_dir) / "run_info.json")
        if earlier:
            calls = [*earlier, run_info]
            run_info = {**run_info, "earlier_calls": earlier,
                        "all_calls_wall_s": sum(call["wall_s"] for call in calls),
                        "all_calls_jobs_computed": sum(call["jobs_computed"] for call in calls)}
        atomic_write_text(Path(out_dir) / "run_info.json", json.dumps(run_info, indent=1))
    if failures:
        raise JobsFailed(label, failures)


_ALL_CALLS_KEYS = ("earlier_calls", "all_calls_wall_s", "all_calls_jobs_computed")


def run_info_calls(info: dict[str, Any]) -> list[dict[str, Any]]:
    """Each call's own run_info in a ``run_info.json`` (:func:`store_results`), oldest first."""
    latest = {key: value for key, value in info.items() if key not in _ALL_CALLS_KEYS}
    return [*info.get("earlier_calls", []), latest]


def _earlier_calls(path: Path) -> list[dict[str, Any]]:
    """The run_info of every call before this one in ``path`` (none if it is missing or unreadable)."""
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except (FileNotFoundError, json.JSONDecodeError):
        return []
    if not isinstance(info, dict) or "wall_s" not in info:
        return []
    return run_info_calls(info)
