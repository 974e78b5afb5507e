"""Tests of the failure judgement on synthetic sequences."""

import math

import numpy as np
import pytest

from splam_filter.core.alignment import Sim3, project_to_so3
from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.protocols import SlamOutput
from splam_filter.core.types import TrackingState, camera_mount, se2_to_se3
from splam_filter.slam.failure import FailureConfig, FailureMonitor, FailureReason, FailureRule

ABSOLUTE = FailureConfig(rule=FailureRule.ABSOLUTE)

MOUNT = camera_mount(0.0, 0.0, 0.3)


def gt_poses(n=60, turn=0.0, speed=0.05):
    """Ground-truth world_from_camera along an arc (speed m/frame, turn rad/frame)."""
    out, x, y, th = [], 0.0, 0.0, 0.0
    for _ in range(n):
        out.append(se2_to_se3(x, y, th) @ MOUNT)
        x += speed * math.cos(th)
        y += speed * math.sin(th)
        th += turn
    return out


# an arbitrary slam_from_world similarity
SLAM_FROM_WORLD = Sim3(0.37, project_to_so3(np.random.default_rng(0).normal(size=(3, 3))), [0.5, -1.0, 2.0])


def to_slam(T_wc):
    return SLAM_FROM_WORLD.transform_pose(T_wc)


def out(i, T=None, state=TrackingState.OK, map_id=0):
    return SlamOutput(i * 0.1, state, T, np.zeros((0, 3)), 2, map_id)


def test_a_perfect_slam_never_fails():
    mon = FailureMonitor()
    for i, T in enumerate(gt_poses(turn=0.02)):
        v = mon.update(out(i, to_slam(T)), T)
        assert not v.failed, v
    assert v.aligned and v.position_error_m < 1e-6 and v.angle_error_deg < 1e-4
    assert mon.first_failure is None


def test_not_initialized_at_start_is_not_a_failure_but_after_init_it_is():
    mon = FailureMonitor()
    gts = gt_poses(30)
    for i in range(5):
        v = mon.update(out(i, None, TrackingState.NOT_INITIALIZED), gts[i])
        assert not v.failed and not v.initialized
    for i in range(5, 20):
        assert not mon.update(out(i, to_slam(gts[i])), gts[i]).failed
    v = mon.update(out(20, None, TrackingState.NOT_INITIALIZED), gts[20])
    assert v.failed and v.reason is FailureReason.NOT_INITIALIZED
    assert mon.first_failure.frame_index == 20


def test_never_initialising_fails_when_a_limit_is_set():
    mon = FailureMonitor(FailureConfig(max_frames_to_initialize=3))
    gts = gt_poses(5)
    verdicts = [mon.update(out(i, None, TrackingState.NOT_INITIALIZED), gts[i]) for i in range(5)]
    assert [v.failed for v in verdicts] == [False, False, False, True, True]


def test_lost_is_a_failure_and_tolerance_is_configurable():
    gts = gt_poses(30)
    for tol, expect in ((0, [True, True]), (1, [False, True])):
        mon = FailureMonitor(FailureConfig(max_consecutive_lost_frames=tol))
        for i in range(20):
            mon.update(out(i, to_slam(gts[i])), gts[i])
        got = [mon.update(out(i, None, TrackingState.LOST), gts[i]).failed for i in (20, 21)]
        assert got == expect
        assert mon.first_failure.reason is FailureReason.LOST


def test_drift_beyond_the_threshold_is_a_position_error():
    mon = FailureMonitor(FailureConfig(max_position_error_m=0.3, rule=FailureRule.ABSOLUTE))
    gts = gt_poses(80, speed=0.05)
    first = None
    for i, T in enumerate(gts):
        Ts = T.copy()
        if i >= 40:  # the estimate slides sideways by 5 cm per frame
            Ts[:3, 3] += (i - 39) * 0.05 * T[:3, 0]
        v = mon.update(out(i, to_slam(Ts)), T)
        if v.failed and first is None:
            first = v
    assert first is not None and first.reason is FailureReason.POSITION_ERROR
    assert 40 < first.frame_index < 60
    assert first.position_error_m > 0.3


def test_a_wrong_heading_is_an_angle_error_even_without_baseline():
    # in-place turn: no baseline, so only the angle can be judged
    mon = FailureMonitor(ABSOLUTE)
    gts = gt_poses(40, turn=0.05, speed=0.0)
    reasons = []
    for i, T in enumerate(gts):
        Ts = T.copy()
        if i >= 20:  # SLAM thinks the turn stopped
            Ts[:3, :3] = gts[19][:3, :3]
        v = mon.update(out(i, to_slam(Ts)), T)
        assert not v.aligned
        reasons.append(v.reason)
    assert reasons[:20] == [FailureReason.NONE] * 20
    assert FailureReason.ANGLE_ERROR in reasons


def test_a_new_map_after_initialisation_is_a_failure():
    mon = FailureMonitor()
    gts = gt_poses(30)
    for i in range(15):
        mon.update(out(i, to_slam(gts[i])), gts[i])
    v = mon.update(out(15, to_slam(gts[15]), map_id=1), gts[15])
    assert v.failed and v.reason is FailureReason.NOT_INITIALIZED


def test_config_and_input_validation():
    with pytest.raises(ConfigError):
        FailureConfig(max_position_error_m=0)
    with pytest.raises(ConfigError):
        FailureConfig(min_frames_for_alignment=1)
    with pytest.raises(ConfigError):
        FailureConfig(rule="step")
    with pytest.raises(ConfigError):
        FailureConfig(max_step_translation_error_m=-0.1)
    with pytest.raises(ConfigError):
        FailureConfig(scale_window_frames=2)
    mon = FailureMonitor()
    with pytest.raises(InvalidInputError):
        mon.update(out(0, None, TrackingState.OK), np.eye(4))
    with pytest.raises(InvalidInputError):
        mon.update(out(0, np.eye(4)), np.eye(3))


def test_the_running_judgement_matches_a_batch_realignment_on_a_long_noisy_drive():
    """The monitor keeps running moments; judge the same frames by re-aligning everything each frame."""
    from splam_filter.core.alignment import rotation_angle_rad, rotation_average, umeyama

    rng = np.random.default_rng(7)
    gts = gt_poses(n=400, turn=0.01)
    mon = FailureMonitor(FailureConfig(max_position_error_m=10.0, max_angle_error_deg=90.0, rule=FailureRule.ABSOLUTE))
    cs, cg, rel = [], [], []
    for i, T in enumerate(gts):
        noisy = to_slam(T)
        noisy[:3, 3] += rng.normal(scale=0.01 * (1 + i / 100), size=3)  # growing drift
        noisy[:3, :3] = project_to_so3(noisy[:3, :3] + rng.normal(scale=0.01, size=(3, 3)))
        v = mon.update(out(i, noisy), T)
        cs.append(noisy[:3, 3]); cg.append(T[:3, 3]); rel.append(T[:3, :3] @ noisy[:3, :3].T)
        if v.aligned:
            S = umeyama(np.array(cs), np.array(cg))
            assert abs(v.position_error_m - np.linalg.norm(S.apply(noisy[:3, 3]) - T[:3, 3])) < 1e-6
        ang = math.degrees(rotation_angle_rad(T[:3, :3].T @ rotation_average(np.array(rel)) @ noisy[:3, :3]))
        assert abs(v.angle_error_deg - ang) < 1e-6
    assert v.aligned and v.position_error_m > 0.01


# ----------------------------------------------------------------- the step rule


def test_slow_scale_drift_fails_the_absolute_rule_but_not_the_step_rule():
    """Own SLAM's scale grows ~1.4x over the 22 m reference loop: harmless for the next step, fatal for an
    absolute Sim(3) fit of the whole trajectory."""
    gts = gt_poses(n=500, turn=0.006, speed=0.04)  # 20 m
    step, absolute = FailureMonitor(), FailureMonitor(ABSOLUTE)
    c = gts[0][:3, 3].copy()
    for i, T in enumerate(gts):
        if i:  # SLAM's motion increments are scaled by a factor drifting from 1.0 to 1.5
            c = c + (1.0 + 0.5 * i / len(gts)) * (T[:3, 3] - gts[i - 1][:3, 3])
        M = T.copy()
        M[:3, 3] = c
        vs = step.update(out(i, to_slam(M)), T)
        absolute.update(out(i, to_slam(M)), T)
        assert not vs.failed, vs
        assert vs.failed_under(ABSOLUTE, FailureRule.ABSOLUTE) == (absolute.first_failure is not None
                                                                    and absolute.first_failure.frame_index <= i
                                                                    and vs.failed_under(ABSOLUTE, FailureRule.ABSOLUTE))
    assert absolute.first_failure is not None and absolute.first_failure.reason is FailureReason.POSITION_ERROR
    assert step.step_index > 10  # automatic 1 m steps on a drive without explicit ones
    assert vs.step_scaled and vs.step_translation_error_m < 0.05


def test_an_error_accrued_within_one_step_fails_it():
    gts = gt_poses(n=120, speed=0.02)
    mon = FailureMonitor()
    first = None
    for i, T in enumerate(gts):
        if i == 60:
            mon.begin_step()
            k = mon.step_index
        Ts = T.copy()
        if i >= 60:  # inside the step the estimate slides sideways, 2 cm per frame
            Ts[:3, 3] += (i - 59) * 0.02 * T[:3, 0]
        v = mon.update(out(i, to_slam(Ts)), T)
        if v.failed and first is None:
            first = v
    assert first is not None and first.reason is FailureReason.STEP_TRANSLATION_ERROR
    assert first.step_index == k and first.frame_index in (72, 73)  # the error reaches 0.25 m on the 13th frame
    assert first.step_translation_error_m > 0.25


def test_errors_do_not_carry_over_from_one_step_to_the_next():
    """0.15 m of error in each of two steps passes; 0.3 m in one step fails."""
    gts = gt_poses(n=100, speed=0.02)

    def run(jumps_at, steps_at):
        mon = FailureMonitor()
        for i, T in enumerate(gts):
            if i in steps_at:
                mon.begin_step()
            Ts = T.copy()
            Ts[:3, 3] += 0.15 * sum(i >= j for j in jumps_at) * T[:3, 0]
            mon.update(out(i, to_slam(Ts)), T)
        return mon.first_failure

    assert run(jumps_at=(55, 85), steps_at=(50, 80)) is None
    f = run(jumps_at=(55, 65), steps_at=(50, 80))
    # the second 0.15 m is a jump across the bound: it waits 15 frames for a map correction that never comes
    assert f is not None and f.reason is FailureReason.STEP_TRANSLATION_ERROR and f.frame_index == 65 + 14
    assert f.step_translation_error_m > 0.25 and f.step_index == 1


def test_an_under_estimated_turn_is_a_step_rotation_error():
    """SLAM sees a third of a 15 deg turn (own SLAM at some starts): a 10 deg error within one step."""
    turn = math.radians(15) / 30
    gts = gt_poses(n=60, turn=0.0, speed=0.02) + []
    T0 = gts[-1]
    mon = FailureMonitor()
    for i, T in enumerate(gts):
        mon.update(out(i, to_slam(T)), T)
    mon.begin_step()
    first = None
    for k in range(1, 31):
        T = T0 @ se2_to_se3(0.0, 0.0, k * turn)
        Ts = T0 @ se2_to_se3(0.0, 0.0, k * turn / 3)
        v = mon.update(out(60 + k, to_slam(Ts)), T)
        if v.failed and first is None:
            first = v
    assert first is not None and first.reason is FailureReason.STEP_ROTATION_ERROR
    assert 6.0 < first.step_rotation_error_deg < 7.0


def test_the_steps_scale_comes_from_before_the_step():
    """A sudden 50% scale change inside a 1 m step is an error of ~0.5 m: it must not be fitted away."""
    gts = gt_poses(n=100, speed=0.02)  # 2 m
    mon = FailureMonitor()
    for i, T in enumerate(gts):
        if i == 50:
            mon.begin_step()
        if i < 50:
            Ts = to_slam(T)
        else:  # from the step's start on, SLAM's motion is 1.3x the true one
            rel = np.linalg.inv(gts[50]) @ T
            rel[:3, 3] *= 1.5
            Ts = to_slam(gts[50] @ rel)
        mon.update(out(i, Ts), T)
    f = mon.first_failure
    assert f is not None and f.reason is FailureReason.STEP_TRANSLATION_ERROR
    # 0.5 * distance travelled in the step > 0.25 m after ~0.5 m (25 frames of 2 cm)
    assert 50 + 24 <= f.frame_index <= 50 + 27
    assert mon.last_step_scale is not None and abs(mon.last_step_scale - 1 / SLAM_FROM_WORLD.scale) < 1e-6


def test_without_a_usable_scale_only_the_rotation_is_judged():
    gts = gt_poses(n=20, speed=0.0, turn=0.01)  # turning in place: no baseline for the scale
    mon = FailureMonitor()
    for i, T in enumerate(gts):
        Ts = T.copy()
        Ts[:3, 3] += 0.5  # a large, constant offset: no step error
        v = mon.update(out(i, to_slam(Ts)), T)
        assert not v.step_scaled and math.isnan(v.step_translation_error_m) and not v.failed


def test_the_step_summary_collects_both_rules_evidence_and_resets_per_step():
    gts = gt_poses(n=80, speed=0.02)
    mon = FailureMonitor()
    for i, T in enumerate(gts):
        if i in (40, 60):
            mon.begin_step()
            assert mon.step_summary.frames == 0 and mon.step_summary.max_translation_error_m == 0.0
        Ts = T.copy()
        if 40 <= i < 60:  # 1 cm per frame sideways within the first explicit step only: 0.2 m at its end
            Ts[:3, 3] += (i - 39) * 0.01 * T[:3, 0]
        elif i >= 60:
            Ts[:3, 3] += 0.2 * T[:3, 0]
        mon.update(out(i, to_slam(Ts)), T)
        if i == 59:
            sm = mon.step_summary
            assert sm.frames == 20 and 0.19 < sm.max_translation_error_m < 0.21
            assert not sm.failed_step_rule  # 0.2 m < 0.25 m
    sm = mon.step_summary  # the second step: the offset is constant (the scale, fitted over the slide, is ~1% off)
    assert sm.frames == 20 and sm.max_translation_error_m < 0.02 and not sm.failed_step_rule


def test_a_reported_map_correction_re_anchors_the_step_instead_of_failing_it():
    """A loop closure moves the pose within the same map: with map_corrected the step restarts there."""
    gts = gt_poses(n=90, speed=0.02)

    def run(flag):
        mon = FailureMonitor()
        for i, T in enumerate(gts):
            if i == 40:
                mon.begin_step()
            Ts = T.copy()
            if i >= 60:  # the correction: every pose from here on 0.5 m away
                Ts[:3, 3] += 0.5 * T[:3, 0]
            o = SlamOutput(i * 0.1, TrackingState.OK, to_slam(Ts), np.zeros((0, 3)), 2, 0, map_corrected=flag and i == 60)
            mon.update(o, T)
        return mon

    jumped = run(False)
    assert jumped.first_failure is not None and jumped.first_failure.reason is FailureReason.STEP_TRANSLATION_ERROR
    corrected = run(True)
    assert corrected.first_failure is None and corrected.corrections == 1


@pytest.mark.parametrize("window_m, flagged", [(None, True), (1.0, False)])
def test_a_scale_change_long_before_the_step_counts_only_with_the_long_window(window_m, flagged):
    """SLAM's scale halves over the first 2 m (as ORB-SLAM3's map settles after initialisation) and then holds for
    2 m of steady tracking; a 2.5 m step after that is tracked perfectly at the new scale.  The 300-frame window
    spans the change, so its fitted scale is 12% off and the perfect step fails (0.31 m); a 1 m window sees only the new scale.
    (The automatic steps during the change are flagged under either window: the scale changes within them.)"""
    gts = gt_poses(n=325, speed=0.02)  # 6.5 m straight, 2 cm per frame
    mon = FailureMonitor(FailureConfig(scale_window_m=window_m))
    slam_pos = np.zeros(3)
    in_step = []
    for i, T in enumerate(gts):
        if i == 200:
            mon.begin_step()
        k = 1.0 + min(i, 100) / 100.0  # SLAM's step length shrinks from 1 to 1/2 of the truth, then holds
        if i:
            slam_pos = slam_pos + (T[:3, 3] - gts[i - 1][:3, 3]) / k
        Ts = T.copy()
        Ts[:3, 3] = slam_pos
        v = mon.update(out(i, to_slam(Ts)), T)
        if i >= 200:
            in_step.append(v)
    assert any(v.reason is FailureReason.STEP_TRANSLATION_ERROR for v in in_step) is flagged
    assert not any(v.failed and v.reason is not FailureReason.STEP_TRANSLATION_ERROR for v in in_step)
    if window_m is not None:
        assert abs(mon.last_step_scale - 2.0 / SLAM_FROM_WORLD.scale) < 1e-6


def test_the_scale_window_length_is_validated():
    with pytest.raises(ConfigError, match="scale_window_m"):
        FailureConfig(scale_window_m=0.1)  # shorter than min_scale_extent_m
    with pytest.raises(ConfigError, match="scale_window_m"):
        FailureConfig(scale_window_m=float("nan"))


def _jump_run(flag_at, n=100, jump_at=60, config=None):
    """A 0.5 m pose jump at ``jump_at`` inside a step, the backend's correction flag at ``flag_at`` (None: never)."""
    gts = gt_poses(n=n, speed=0.02)
    mon = FailureMonitor(config)
    verdicts = []
    for i, T in enumerate(gts):
        if i == 40:
            mon.begin_step()
        Ts = T.copy()
        if i >= jump_at:
            Ts[:3, 3] += 0.5 * T[:3, 0]
        o = SlamOutput(i * 0.1, TrackingState.OK, to_slam(Ts), np.zeros((0, 3)), 2, 0, map_corrected=i == flag_at)
        verdicts.append(mon.update(o, T))
    return mon, verdicts


def test_a_correction_reported_a_few_frames_after_its_jump_absorbs_it():
    """ORB-SLAM3 raises map_changed a few frames after the corrected pose arrives (5 on the reference loop)."""
    mon, vs = _jump_run(flag_at=65)
    assert mon.first_failure is None and mon.corrections == 1 and mon.absorbed_jumps == 1
    held = [v for v in vs if v.pending_correction]
    assert [v.frame_index for v in held] == list(range(60, 65))
    cfg = FailureConfig()
    assert not any(v.failed or v.failed_under(cfg, FailureRule.STEP) for v in held)
    assert held[0].step_translation_error_m > 0.25  # the jump's error is reported, just not judged yet


def test_a_jump_with_no_correction_within_the_wait_fails_at_the_end_of_the_wait():
    mon, vs = _jump_run(flag_at=None)
    f = mon.first_failure
    assert f is not None and f.reason is FailureReason.STEP_TRANSLATION_ERROR and f.frame_index == 60 + 14
    assert 0.45 < f.step_translation_error_m < 0.55 and f.failed_under(FailureConfig(), FailureRule.STEP)
    late, _ = _jump_run(flag_at=80)  # too late: the failure stands
    assert late.first_failure is not None and late.first_failure.frame_index == 74 and late.absorbed_jumps == 0


def test_the_wait_can_be_turned_off_and_pending_errors_stay_out_of_the_step_summary():
    mon, _ = _jump_run(flag_at=65, config=FailureConfig(correction_wait_frames=0))
    assert mon.first_failure is not None and mon.first_failure.frame_index == 60
    mon, _ = _jump_run(flag_at=None, n=63)  # stops while waiting
    sm = mon.step_summary
    assert mon.first_failure is None and sm.frames == 23 and sm.max_translation_error_m < 0.01
    assert not sm.failed_step_rule


@pytest.mark.parametrize("bad", [{"correction_wait_frames": -1}, {"correction_wait_frames": 1.5},
                                 {"correction_jump_m": 0.0}, {"correction_jump_deg": float("nan")}])
def test_the_correction_wait_is_validated(bad):
    with pytest.raises(ConfigError):
        FailureConfig(**bad)


def test_a_wait_still_open_when_the_step_ends_fails_that_step():
    mon, _ = _jump_run(flag_at=None, n=63)  # the executed step ends 3 frames after the jump
    assert mon.first_failure is None
    v = mon.end_step()
    assert v is not None and v.failed and v.reason is FailureReason.STEP_TRANSLATION_ERROR
    assert v.step_index == 1 and v.frame_index == 62 and mon.first_failure is v
    assert mon.step_summary.failed_step_rule and mon.step_summary.max_translation_error_m > 0.45
    assert mon.end_step() is None  # judged once
    quiet, _ = _jump_run(flag_at=61, n=63)
    assert quiet.end_step() is None and quiet.first_failure is None
