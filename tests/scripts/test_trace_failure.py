"""scripts/trace_failure.py: the failing step's frames picked from a run's judged frames."""


def _row(t, step, failed=False, map_id=0):
    return {"t": t, "step": step, "map": map_id, "failed": failed}


def test_failing_step_is_the_failed_frames_step_up_to_the_failure(load_script):
    mod = load_script("trace_failure")
    rows = [_row(0.0, 0), _row(0.1, 1), _row(0.2, 1), _row(0.3, 2), _row(0.4, 2), _row(0.5, 2, failed=True),
            _row(0.6, 2, failed=True), _row(0.7, 3)]
    assert [r["t"] for r in mod.failing_step(rows, 90)] == [0.3, 0.4, 0.5]  # from the step's first frame
    assert [r["t"] for r in mod.failing_step(rows, 2)] == [0.4, 0.5]  # at most the last N frames
    assert mod.failing_step([_row(0.0, 0), _row(0.1, 1)], 90) == []  # nothing failed
    # a new map within the same step index starts the step over
    rows = [_row(0.0, 1, map_id=0), _row(0.1, 1, map_id=1), _row(0.2, 1, failed=True, map_id=1)]
    assert [r["t"] for r in mod.failing_step(rows, 90)] == [0.1, 0.2]


def test_the_frame_log_wraps_and_restores_the_failure_monitor(load_script):
    import math

    import numpy as np

    from splam_filter.core.protocols import SlamOutput
    from splam_filter.core.types import TrackingState
    from splam_filter.slam.failure import FailureMonitor

    mod = load_script("trace_failure")
    orig = FailureMonitor.update
    with mod.FrameLog() as log:
        m = FailureMonitor()
        for i in range(3):
            T = np.eye(4)
            T[0, 3] = 0.01 * i
            m.update(SlamOutput(i / 30, TrackingState.OK, T, np.zeros((0, 3))), T)
    assert FailureMonitor.update is orig and len(log.rows) == 3
    assert log.rows[0]["state"] == "ok" and log.rows[2]["reason"] == "none" and not log.rows[2]["failed"]
    assert log.rows[2]["true_step_m"] is not None and not math.isnan(log.rows[2]["true_step_m"])
