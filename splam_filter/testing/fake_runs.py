"""Fake run functions for the eval runner's tests (every one is named fake_...).

They stand in for :func:`splam_filter.experiments.run.run_one` (no simulation): importable by name, so worker
processes started with ``spawn`` can run them.  Each execution appends the spec's key to the file named by
the environment variable ``SPLAM_FAKE_RUN_LOG`` when it is set, so a test can count executions across
processes.
"""

from __future__ import annotations

import os
import time

from splam_filter.experiments.run import RunRecord
from splam_filter.experiments.spec import RunSpec

LOG_ENV = "SPLAM_FAKE_RUN_LOG"


def _log(spec: RunSpec) -> None:
    path = os.environ.get(LOG_ENV)
    if path:
        with open(path, "a") as f:
            f.write(spec.key() + "\n")


def fake_run_record(spec: RunSpec) -> RunRecord:
    """A deterministic record: even seeds reach the goal, odd seeds fail SLAM at ``seed`` seconds."""
    _log(spec)
    ok = spec.seed % 2 == 0
    return RunRecord(
        key=spec.key(), map=spec.map, task=spec.task, planner=spec.planner, scorer=spec.scorer, slam=spec.slam,
        variant=spec.variant, seed=spec.seed, camera=spec.camera, threshold=spec.threshold,
        table="reward prior" if spec.scorer == "q" else None, outcome="reached" if ok else "slam_failed",
        success=ok, message="fake", failure_reason=None if ok else "lost", failure_time_s=None if ok else float(spec.seed),
        path_length_m=10.0 + spec.seed, sim_time_s=30.0 + spec.seed, cycles=5, recoveries=spec.seed % 3,
        vetoes=spec.seed % 3, ate_rmse_m=0.01 * (1 + spec.seed), ate_frames=100, final_error_m=0.1 if ok else 3.0,
        wall_time_s=0.0, rrd=spec.rrd, generator="FakeGenerator", git_commit=None)


def fake_run_raising(spec: RunSpec) -> RunRecord:
    """Raises ``RuntimeError`` for seed 1; :func:`fake_run_record` otherwise."""
    if spec.seed == 1:
        _log(spec)
        raise RuntimeError("fake failure in run seed 1")
    return fake_run_record(spec)


def fake_run_exiting(spec: RunSpec) -> RunRecord:
    """Kills its own process (``os._exit(3)``, as a native crash would) for seed 1; :func:`fake_run_record`
    otherwise (after a short sleep, so the other runs are in flight when the worker dies)."""
    if spec.seed == 1:
        _log(spec)
        os._exit(3)
    time.sleep(0.2)
    return fake_run_record(spec)


def fake_run_slow(spec: RunSpec) -> RunRecord:
    """:func:`fake_run_record` after 4 s (for interruption tests: with 8 runs on 2 workers, at least 12 s remain
    after the second record for the test's SIGINT to land, even on a loaded machine; with 2 s an eval under a
    load of ~10 finished before the signal)."""
    time.sleep(4.0)
    return fake_run_record(spec)


__all__ = ["LOG_ENV", "fake_run_exiting", "fake_run_raising", "fake_run_record", "fake_run_slow"]
