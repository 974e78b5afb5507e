"""Run many independent :class:`RunSpec` s in worker processes and store each record as it finishes.

:func:`run_specs` skips the runs already in the results folder (resume), runs the rest in a
``concurrent.futures.ProcessPoolExecutor`` with the ``spawn`` start method (each worker builds its own
renderer and SLAM backend; ``workers=0`` runs in this process, for debugging), and appends each record to
``runs.jsonl`` the moment it arrives.  Records depend on the spec only (seeds are in it), not on the number
of workers or the order they finish in (except ``wall_time_s``).

Failures are recorded, not fatal:

* a run that raises becomes an ``error`` record carrying ``ExceptionType: message``;
* a worker process that dies (a SLAM child crash taking it down, ``os._exit``, a segfault) breaks the pool:
  the runs in flight are re-run one at a time in a fresh pool, so the run that kills its worker alone is
  recorded as ``error`` ("worker process died ...") and the others are unharmed;
* Ctrl-C (``KeyboardInterrupt``) stops the workers and re-raises; every finished run is already on disk and
  the unfinished ones are not recorded, so the same command resumes.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Sequence

from splam_filter.experiments.run import error_record, run_one
from splam_filter.experiments.spec import RunSpec
from splam_filter.experiments.store import ResultsStore

RunFn = Callable[[RunSpec], Any]


def _worker_init() -> None:  # pragma: no cover - runs in the worker
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it stops the workers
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


def _terminate(pool: ProcessPoolExecutor) -> None:
    """Stop a pool's workers now (the executor has no public way to kill running tasks)."""
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)


def run_specs(specs: Sequence[RunSpec], store: ResultsStore, *, workers: int = 1, run_fn: RunFn = run_one,
              on_record: Callable[[dict[str, Any], int, int], None] | None = None) -> list[dict[str, Any]]:
    """Run every spec not yet in ``store`` (module docstring); returns the new records in finishing order.

    ``run_fn``: the function run per spec (default :func:`run_one`; tests inject fakes from
    :mod:`splam_filter.testing.fakes`; with ``workers >= 1`` it must be importable by name).
    ``on_record(record, n_done, n_total)``: called after each record is stored (progress).
    """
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

    if workers <= 0:
        try:  # as in a worker (_worker_init): one OpenCV thread, so records match whatever the worker count
            import cv2

            cv2.setNumThreads(1)
        except ImportError:  # pragma: no cover - OpenCV is a hard dependency
            pass
        for s in todo:
            keep(_call(run_fn, s))
        return out

    # inherited by the workers before they import numpy / OpenCV: one thread each, EGL rendering
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    ctx = multiprocessing.get_context("spawn")
    queue = deque(todo)
    isolate: deque[RunSpec] = deque()  # runs in flight when a worker died: re-run one at a time

    while queue or isolate:
        alone = bool(isolate)
        source = isolate if alone else queue
        n = 1 if alone else max(1, int(workers))
        pool = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init)
        running: dict[Future, RunSpec] = {}
        try:
            while source or running:
                while source and len(running) < n:
                    s = source.popleft()
                    running[pool.submit(_call, run_fn, s)] = s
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
    return out


def shipped_baseline_digests(specs) -> dict[str, str]:
    """sha256 (16 hex) of the shipped SVM / NBV files the runs of ``specs`` use (an svm run without a model file,
    an nbv run; a results folder is tied to them as to the shipped Q table)."""
    import hashlib

    from splam_filter.core.shipped import shipped_baseline_path

    out = {}
    for kind in ("svm", "nbv"):
        if any(s.scorer == kind and (kind == "nbv" or s.table is None) for s in specs):
            out[f"{kind} (shipped)"] = hashlib.sha256(shipped_baseline_path(kind).read_bytes()).hexdigest()[:16]
    return out


def experiment_config(plan) -> dict[str, Any]:
    """What ``config.json`` holds: the resolved experiment, the planned run counts, what is not run, the machine."""
    from datetime import datetime, timezone

    from splam_filter.demo import machine_info

    import hashlib

    digests = {scorer: hashlib.sha256(open(path, "rb").read()).hexdigest()[:16] for scorer, path in plan.config.tables
               if path != "prior"}
    if any(s.scorer == "q" and s.table is None for s in plan.specs):  # a results folder is tied to the shipped table
        from splam_filter.core.shipped import shipped_table_path

        digests["q (shipped)"] = hashlib.sha256(shipped_table_path().read_bytes()).hexdigest()[:16]
    digests.update(shipped_baseline_digests(plan.specs))
    return {"experiment": plan.config.to_dict(), "artifacts_sha256": digests, "planned": plan.planned_counts(),
            "n_runs": len(plan.specs),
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


def run_experiment(plan, out_dir, *, workers: int | None = None, run_fn: RunFn = run_one, printer=print,
                   progress: bool = True) -> list[dict[str, Any]]:
    """Run an :class:`~splam_filter.experiments.named.ExperimentPlan` into ``out_dir`` (resuming what is there;
    another configuration there raises :class:`~splam_filter.core.errors.ResultsMismatchError`).
    ``workers``: None = one per core.  ``progress``: a tqdm bar when tqdm is installed (one line per run
    either way).  Returns the new records."""
    store = ResultsStore(out_dir, experiment_config(plan))
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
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
        return run_specs(plan.specs, store, workers=workers, run_fn=run_fn, on_record=on_record)
    finally:
        if bar is not None:
            bar.close()


__all__ = ["experiment_config", "progress_line", "run_experiment", "run_specs", "shipped_baseline_digests"]
