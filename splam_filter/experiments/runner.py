"""Run many independent :class:`RunSpec` s and store each record, in this process, as it finishes.

:func:`run_specs` skips the runs already in the results folder (resume) and hands the rest to one
:class:`Backend`, the only choice of where runs execute (:func:`execution_backend` makes it from the command
line's ``--workers`` / ``--ray``):

* :class:`ProcessPool` (the default, one worker per core): a ``concurrent.futures.ProcessPoolExecutor`` with
  the ``spawn`` start method (each worker builds its own renderer and SLAM backend);
* :class:`InProcess` (``workers=0``): one after the other in this process, for debugging;
* :class:`~splam_filter.experiments.ray_backend.RayBackend` (``--ray ADDRESS``, extra ``[ray]``): one Ray task
  of 1 CPU per run, on a local instance or a cluster.

Each record is appended to ``runs.jsonl`` the moment it arrives.  Records depend on the spec only (seeds are
in it), not on the backend, the number of workers or the order they finish in (except ``wall_time_s``).

Failures are recorded, not fatal:

* a run that raises becomes an ``error`` record carrying ``ExceptionType: message``;
* a worker process that dies (a SLAM child crash taking it down, ``os._exit``, a segfault) breaks the pool:
  the runs in flight are re-run one at a time in a fresh pool, so the run that kills its worker alone is
  recorded as ``error`` ("worker process died ...") and the others are unharmed (on Ray: the task is
  retried once, then recorded so);
* Ctrl-C (``KeyboardInterrupt``) stops the workers and re-raises; every finished run is already on disk and
  the unfinished ones are not recorded, so the same command resumes.  SIGTERM to a pooled eval is handled the
  same way, and on Linux a worker whose parent dies (even by SIGKILL) is sent SIGTERM by the kernel.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence

from splam_filter.core.errors import ConfigError
from splam_filter.experiments.run import error_record, run_one
from splam_filter.experiments.spec import RunSpec
from splam_filter.experiments.store import ResultsStore

RunFn = Callable[[RunSpec], Any]


def _die_with_parent() -> None:  # pragma: no cover - runs in the worker
    """Linux: the kernel sends this worker SIGTERM when its parent dies, however it died (``kill -9`` too).
    Without it a worker outlived a killed ``eval`` and started the next queued run (found with ORB-SLAM3:
    an orphaned worker and its SLAM child kept a core busy).  Elsewhere: nothing (the parent's handlers only)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the parent died before the call: the signal would never come
        os._exit(1)


def _worker_init() -> None:  # pragma: no cover - runs in the worker
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it stops the workers
    _die_with_parent()
    try:  # one OpenCV thread per worker: the workers already fill the cores, and results do not depend on threads
        import cv2

        cv2.setNumThreads(1)
    except ImportError:  # pragma: no cover - OpenCV is a hard dependency
        pass


def _call(run_fn: RunFn, spec: RunSpec) -> dict[str, Any]:
    """Run one spec; an exception becomes an ``error`` record (in the worker, so its message survives)."""
    t0 = time.perf_counter()
    try:
        rec = run_fn(spec)
        return rec.to_dict() if hasattr(rec, "to_dict") else dict(rec)
    except Exception as e:  # noqa: BLE001 - any failure of one run is that run's record, the eval carries on
        return error_record(spec, f"{type(e).__name__}: {e}", time.perf_counter() - t0).to_dict()


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """While the pool runs, SIGTERM (``kill PID``, a scheduler's stop) is handled as Ctrl-C: the workers are
    stopped, finished runs stay on disk, KeyboardInterrupt propagates.  Without it the default action killed the
    parent alone and left its workers running.  Only from the main thread (where Python allows handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt(f"signal {signum} (SIGTERM)")

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop a pool's workers now (the executor has no public way to kill running tasks)."""
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)


class Backend(Protocol):
    """Where the runs of an evaluation execute: the one choice :func:`run_specs` delegates.

    ``run(todo, run_fn, keep)`` runs ``run_fn`` on every spec of ``todo`` and calls ``keep(record)`` in this
    process for each record as it arrives (``keep`` stores it: one fsynced JSON line).  A run that raises or
    whose worker dies must still reach ``keep``, as an ``error`` record; ``KeyboardInterrupt`` stops the
    workers and propagates, with nothing of an unfinished run kept.  Implementations: :class:`InProcess`,
    :class:`ProcessPool`, :class:`~splam_filter.experiments.ray_backend.RayBackend`.
    """

    def run(self, todo: Sequence[RunSpec], run_fn: RunFn, keep: Callable[[dict[str, Any]], None]) -> None: ...

    def describe(self) -> str: ...


@dataclass(frozen=True)
class InProcess:
    """Every run in this process, one after the other (``--workers 0``: debugging, and the cheapest tests)."""

    def describe(self) -> str:
        return "in this process"

    def run(self, todo: Sequence[RunSpec], run_fn: RunFn, keep: Callable[[dict[str, Any]], None]) -> None:
        try:  # as in a worker (_worker_init): one OpenCV thread, so records match whatever the worker count
            import cv2

            cv2.setNumThreads(1)
        except ImportError:  # pragma: no cover - OpenCV is a hard dependency
            pass
        for s in todo:
            keep(_call(run_fn, s))


@dataclass(frozen=True)
class ProcessPool:
    """``workers`` spawned worker processes on this machine, one run per task (module docstring: a dead
    worker's runs in flight are re-run one at a time, so only the run that kills its worker is an error)."""

    workers: int

    def __post_init__(self) -> None:
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise ConfigError(f"ProcessPool.workers must be an integer >= 1, got {self.workers!r} "
                              "(use InProcess, --workers 0, to run in this process)")

    def describe(self) -> str:
        return f"{self.workers} worker process(es)"

    def run(self, todo: Sequence[RunSpec], run_fn: RunFn, keep: Callable[[dict[str, Any]], None]) -> None:
        # inherited by the workers before they import numpy / OpenCV: one thread each, EGL rendering
        os.environ.setdefault("MUJOCO_GL", "egl")
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        ctx = multiprocessing.get_context("spawn")
        with _sigterm_as_interrupt():
            self._run(ctx, deque(todo), run_fn, keep)

    def _run(self, ctx, queue: deque, run_fn: RunFn, keep: Callable[[dict[str, Any]], None]) -> None:
        isolate: deque[RunSpec] = deque()  # runs in flight when a worker died: re-run one at a time

        while queue or isolate:
            alone = bool(isolate)
            source = isolate if alone else queue
            n = 1 if alone else self.workers
            pool = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init)
            running: dict[Future, RunSpec] = {}
            try:
                while source or running:
                    submit_broken = False
                    while source and len(running) < n:
                        s = source.popleft()
                        try:
                            running[pool.submit(_call, run_fn, s)] = s
                        except BrokenProcessPool:  # a worker died before its future said so: s never started
                            source.appendleft(s)
                            submit_broken = True
                            break
                    if submit_broken and not running:
                        break  # nothing in flight to learn from: a fresh pool for the same runs
                    finished, _ = wait(running, return_when=FIRST_COMPLETED)
                    broken = False
                    for f in finished:
                        s = running.pop(f)
                        try:
                            keep(f.result())
                        except BrokenProcessPool as e:
                            broken = True
                            if alone:
                                keep(error_record(s, f"worker process died while running this run (a crash in native "
                                                     f"code, e.g. the SLAM child, or os._exit): {e}").to_dict())
                            else:
                                isolate.append(s)
                    if broken:
                        for f, s in running.items():  # they died with the pool: re-run each alone
                            isolate.append(s)
                        running.clear()
                        break
                    if alone and not isolate and not running:
                        break  # isolation done: back to the shared pool for the rest of the queue
            except BaseException:
                _terminate(pool)
                raise
            pool.shutdown(wait=True)


def execution_backend(workers: int | None = None, ray: str | None = None) -> Backend:
    """The backend the command line asks for: ``ray`` (a Ray address: ``auto``, ``ray://host:port``,
    ``host:port`` or ``local``) -> :class:`~splam_filter.experiments.ray_backend.RayBackend` (``workers`` must
    then be None: the cluster's CPUs decide); else ``workers`` None = one process per core, 0 = in this
    process, N = a pool of N."""
    if ray is not None:
        if workers is not None:
            raise ConfigError(f"--workers {workers} and --ray {ray}: choose one (on Ray every run is one task of "
                              "1 CPU and the cluster's CPUs decide how many run at once)")
        from splam_filter.experiments.ray_backend import RayBackend, RayConfig

        return RayBackend(RayConfig(address=ray))
    workers = (os.cpu_count() or 1) if workers is None else workers
    return InProcess() if workers <= 0 else ProcessPool(int(workers))


def run_specs(specs: Sequence[RunSpec], store: ResultsStore, *, workers: int = 1, backend: Backend | None = None,
              run_fn: RunFn = run_one,
              on_record: Callable[[dict[str, Any], int, int], None] | None = None) -> list[dict[str, Any]]:
    """Run every spec not yet in ``store`` (module docstring); returns the new records in finishing order.

    ``backend``: where the runs execute (:class:`InProcess`, :class:`ProcessPool`, a
    :class:`~splam_filter.experiments.ray_backend.RayBackend`); None: ``execution_backend(workers)``
    (``workers=0``: in this process).
    ``run_fn``: the function run per spec (default :func:`run_one`; tests inject fakes from
    :mod:`splam_filter.testing.fake_runs`; in worker processes it must be importable by name).
    ``on_record(record, n_done, n_total)``: called after each record is stored (progress).
    """
    backend = execution_backend(workers) if backend is None else backend
    done = store.done_keys()
    seen: set[str] = set()
    todo = []
    for s in specs:
        k = s.key()
        if k not in done and k not in seen:
            seen.add(k)
            todo.append(s)
    total = len(todo)
    out: list[dict[str, Any]] = []

    def keep(rec: dict[str, Any]) -> None:
        store.append(rec)
        out.append(rec)
        if on_record is not None:
            on_record(rec, len(out), total)

    if todo:
        backend.run(todo, run_fn, keep)
    return out


def _uses_shipped(spec, kind: str) -> bool:
    """Whether ``spec`` scores with the shipped artifact ``kind``: a q or svm run without a file, an n3d run without a
    threshold, any nbv run (its NbvConfig comes from the shipped file even at a given threshold)."""
    if spec.scorer != kind:
        return False
    return spec.table is None if kind in ("q", "svm") else kind == "nbv" or spec.threshold is None


def shipped_digests(specs) -> dict[str, str]:
    """sha256 (16 hex) of the shipped artifacts (Q table, SVM, NBV, N3D) the runs of ``specs`` use, one per kind and
    camera profile, so a results folder is tied to them: ``"q (shipped)"`` etc. for the fast profile's (the keys
    folders had before other profiles shipped), ``"q (shipped NAME)"`` for another's; an artifact that does not ship
    is skipped (those runs are not run: :func:`splam_filter.experiments.run.unavailable_reason`)."""
    import hashlib

    from splam_filter.core.shipped import PROFILE_NAMES, is_shipped, shipped_artifact_path

    out = {}
    for kind in ("q", "svm", "nbv", "n3d"):
        for cam in sorted({s.camera for s in specs if _uses_shipped(s, kind)}):
            name = PROFILE_NAMES.get(cam)
            if name is None or not is_shipped(name, kind):
                continue
            key = f"{kind} (shipped)" if cam == "fast" else f"{kind} (shipped {name})"
            out[key] = hashlib.sha256(shipped_artifact_path(kind, name).read_bytes()).hexdigest()[:16]
    return out


def experiment_config(plan) -> dict[str, Any]:
    """What ``config.json`` holds: the resolved experiment, the planned run counts, what is not run, the machine."""
    from datetime import datetime, timezone

    from splam_filter.demo import machine_info

    import hashlib

    digests = {scorer: hashlib.sha256(open(path, "rb").read()).hexdigest()[:16] for scorer, path in plan.config.tables
               if path != "prior"}
    digests.update(shipped_digests(plan.specs))
    return {"experiment": plan.config.to_dict(), "artifacts_sha256": digests, "planned": plan.planned_counts(),
            "n_runs": len(plan.specs),
            # how the robot is placed at the start (RunSpec.start_jitter_*): a folder from before placement
            # jitter has no such key, so it is refused rather than mixed with jittered runs
            "start_placement": sorted({(float(s.start_jitter_m), float(s.start_jitter_deg)) for s in plan.specs}),
            "not_run": [list(x) for x in plan.not_run], "machine": machine_info(),
            "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds")}


def progress_line(rec: dict[str, Any], n_done: int, n_total: int) -> str:
    """One line per finished run (``table: reward prior`` on every run scored by the prior)."""
    import os as _os

    parts = [f"[{n_done}/{n_total}] {_os.path.basename(str(rec['map']))}:{rec['task']} {rec['planner']}/{rec['scorer']} "
             f"{rec['slam']} {rec['variant']} seed {rec['seed']}: {rec['outcome']}"]
    if rec["outcome"] == "error":
        parts.append(str(rec.get("message")))
    else:
        parts.append(f"{'success' if rec.get('success') else 'no success'}; {rec.get('path_length_m') or 0:.1f} m in "
                     f"{rec.get('sim_time_s') or 0:.0f} s sim, {rec.get('vetoes')} vetoes, {rec.get('recoveries')} "
                     f"recoveries, ATE {'-' if rec.get('ate_rmse_m') is None else format(rec['ate_rmse_m'], '.3f')} m"
                     + (f", first SLAM failure {rec['failure_reason']} at {rec['failure_time_s']:.1f} s"
                        if rec.get("failure_reason") else "")
                     + (f", {rec['relocalisations']} relocalisation drives" if rec.get("relocalisations") is not None else ""))
    if rec.get("table"):
        parts.append(f"table: {rec['table']}")
    parts.append(f"{rec.get('wall_time_s', 0):.0f} s wall")
    return "; ".join(parts)


def run_experiment(plan, out_dir, *, workers: int | None = None, backend: Backend | None = None,
                   run_fn: RunFn = run_one, printer=print, progress: bool = True) -> list[dict[str, Any]]:
    """Run an :class:`~splam_filter.experiments.named.ExperimentPlan` into ``out_dir`` (resuming what is there;
    another configuration there raises :class:`~splam_filter.core.errors.ResultsMismatchError`).
    ``backend``: where the runs execute (:class:`Backend`); None: ``execution_backend(workers)``, ``workers``
    None = one process per core.  ``progress``: a tqdm bar when tqdm is installed (one line per run either
    way).  Returns the new records."""
    store = ResultsStore(out_dir, experiment_config(plan))
    backend = execution_backend(workers) if backend is None else backend
    done = store.done_keys()
    todo = [s for s in plan.specs if s.key() not in done]
    bar = None
    if progress and todo:
        try:
            from tqdm import tqdm

            bar = tqdm(total=len(todo), desc="eval", unit="run")
        except ImportError:
            bar = None
    write = bar.write if bar is not None else printer

    def on_record(rec, n_done, n_total):
        write(progress_line(rec, n_done, n_total))
        if bar is not None:
            bar.update(1)

    try:
        return run_specs(plan.specs, store, backend=backend, run_fn=run_fn, on_record=on_record)
    finally:
        if bar is not None:
            bar.close()


__all__ = ["Backend", "InProcess", "ProcessPool", "execution_backend", "experiment_config", "progress_line",
           "run_experiment", "run_specs", "shipped_digests"]
