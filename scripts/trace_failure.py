"""Trace the step a navigation run's SLAM failed in, frame by frame: how the step rule's errors grew.

    python scripts/trace_failure.py --map map3 --seed 0 [--scorer naive] [--slam orbslam3] [--camera fast]
        [--planner bernstein-dir] [--start-facing away_from_route] [--metric-window 3] [--metric-mode compass]
        [--obstacle-layer] [--frames 90] [--steps] [--views OUT.png] [--json OUT.json]

The run is exactly ``splam-filter eval``'s (:func:`splam_filter.experiments.run.run_one`); this script wraps the
run's one failure judgement (:meth:`splam_filter.slam.failure.FailureMonitor.update`) to keep every frame's
verdict with what the backend said on it, and prints, for the failing step (its first frame on, at most the last
``--frames`` frames before the failure): time, tracking state, map id, the backend's map-correction flag, its
keyframe count, the step translation error (m, at the running scale), the step rotation error (deg), the scale
the step is judged at (true metres per SLAM unit) and the true and SLAM step translations.  It answers whether a
failure was a jump (a map correction, a relocalisation) or grew frame by frame (scale or heading drifting within
the step), and which error crossed its bound.  Ground truth is used here only to explain a verdict.

``--steps``: every step's end, with the direction error of SLAM's step translation against the true one (azimuth
and elevation in the step-start camera frame): a step whose length SLAM gets right but whose direction it gets
wrong fails the translation bound as surely as a scale slide.  ``--views``: the true camera images at the failing
step's first, middle and last frame, side by side (what SLAM was looking at).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from splam_filter.slam import failure as fm  # noqa: E402


class FrameLog:
    """Wraps ``FailureMonitor.update`` (every monitor of the run) to keep one row per judged frame."""

    def __init__(self) -> None:
        self.rows: list[dict] = []
        self._orig = None

    def __enter__(self) -> "FrameLog":
        log, orig = self, fm.FailureMonitor.update
        self._orig = orig

        def update(monitor, output, gt):
            v = orig(monitor, output, gt)
            row = {"t": round(float(output.timestamp_s), 3), "state": output.tracking.name.lower(),
                   "map": int(output.map_id), "corrected": bool(output.map_corrected),
                   "keyframes": int(output.n_keyframes), "step": int(v.step_index), "reason": v.reason.value,
                   "failed": bool(v.failed), "pending": bool(v.pending_correction),
                   "step_t_err_m": _r(v.step_translation_error_m), "step_r_err_deg": _r(v.step_rotation_error_deg)}
            g = np.asarray(gt, dtype=float)
            row["gt_cam_xyz"] = [_r(v) for v in g[:3, 3]]  # the true camera position in the world (m)
            row["gt_cam_yaw_deg"] = _r(math.degrees(math.atan2(g[1, 2], g[0, 2])), 2)  # its optical axis' heading
            anchor = getattr(monitor, "_anchor", None)
            if anchor is not None and output.slam_from_camera is not None:
                A_slam, A_gt, scale = anchor
                rel_slam = np.linalg.solve(A_slam, np.asarray(output.slam_from_camera, dtype=float))
                rel_gt = np.linalg.solve(A_gt, np.asarray(gt, dtype=float))
                row["scale"] = _r(scale) if scale is not None else None
                row["true_step_m"] = _r(float(np.linalg.norm(rel_gt[:3, 3])))
                row["slam_step_m"] = _r(float(np.linalg.norm(rel_slam[:3, 3])) * scale) if scale is not None else None
                # the step's translation in the step-start camera frame (x right, y down, z along the view)
                row["true_step_xyz"] = [_r(v) for v in rel_gt[:3, 3]]
                row["slam_step_xyz"] = ([_r(v * scale) for v in rel_slam[:3, 3]] if scale is not None else None)
            log.rows.append(row)
            return v

        fm.FailureMonitor.update = update
        return self

    def __exit__(self, *exc) -> None:
        fm.FailureMonitor.update = self._orig


def _r(x, nd: int = 3):
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else round(float(x), nd)


def failing_step(rows: list[dict], max_frames: int) -> list[dict]:
    """The rows of the step the first failed frame belongs to, up to and including that frame (at most the last
    ``max_frames``); [] when nothing failed."""
    k = next((i for i, r in enumerate(rows) if r["failed"]), None)
    if k is None:
        return []
    step = rows[k]["step"]
    lo = k
    while lo > 0 and rows[lo - 1]["step"] == step and rows[lo - 1]["map"] == rows[k]["map"]:
        lo -= 1
    return rows[max(lo, k - max_frames + 1):k + 1]


def _direction(v) -> tuple[float, float]:
    """Azimuth (deg, atan2(x, z): the angle about the camera's vertical axis from its view axis) and elevation
    (deg, + up) of a camera-frame vector (x right, y down, z along the view)."""
    return math.degrees(math.atan2(v[0], v[2])), math.degrees(math.atan2(-v[1], math.hypot(v[0], v[2])))


def step_summaries(rows: list[dict], min_step_m: float = 0.2) -> list[dict]:
    """One row per (map, step): its last judged frame with the direction error of SLAM's step translation (at the
    running scale) against the true one, for steps whose true translation reached ``min_step_m`` (a shorter step's
    direction is noise)."""
    last: dict[tuple[int, int], dict] = {}
    counts: dict[tuple[int, int], int] = {}
    for r in rows:
        if r.get("true_step_xyz") is None or r.get("slam_step_xyz") is None:
            continue
        k = (r["map"], r["step"])
        last[k] = r
        counts[k] = counts.get(k, 0) + 1
    out = []
    for k, r in last.items():
        t, m = r["true_step_xyz"], r["slam_step_xyz"]
        if r["true_step_m"] is None or r["true_step_m"] < min_step_m:
            continue
        (az_t, el_t), (az_m, el_m) = _direction(t), _direction(m)
        az = (az_m - az_t + 180.0) % 360.0 - 180.0
        out.append({"map": k[0], "step": k[1], "t_end": r["t"], "frames": counts[k], "true_m": r["true_step_m"],
                    "slam_m": r["slam_step_m"], "az_err_deg": _r(az, 1), "el_err_deg": _r(el_m - el_t, 1),
                    "t_err_m": r["step_t_err_m"], "r_err_deg": r["step_r_err_deg"], "scale": r.get("scale")})
    return out


def render_views(spec, rows: list[dict], out_png: str) -> None:
    """The true camera view at the first, middle and last row (the robot posed so its camera sits where the row's
    true camera was), side by side in one PNG."""
    import cv2

    from splam_filter.core.types import Pose2D
    from splam_filter.sim.maps import load_map
    from splam_filter.sim.world import CameraConfig, World

    cam = CameraConfig.fast() if spec.camera == "fast" else CameraConfig.default()
    off = cam.base_from_camera()[:2, 3]  # the camera's planar offset in the base frame
    imgs = []
    with World.from_spec(load_map(spec.map), camera=cam) as world:
        for r in (rows[0], rows[len(rows) // 2], rows[-1]):
            x, y, _ = r["gt_cam_xyz"]
            yaw = math.radians(r["gt_cam_yaw_deg"])
            c, s_ = math.cos(yaw), math.sin(yaw)
            imgs.append(world.render(Pose2D(x - (c * off[0] - s_ * off[1]), y - (s_ * off[0] + c * off[1]), yaw)))
    cv2.imwrite(out_png, cv2.cvtColor(np.hstack(imgs), cv2.COLOR_RGB2BGR))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--map", required=True)
    ap.add_argument("--task", default="default")
    ap.add_argument("--scorer", default="naive")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--slam", default="own", help="the backend (default own, as eval)")
    ap.add_argument("--camera", default="fast")
    ap.add_argument("--planner", default="bernstein-dir")
    ap.add_argument("--start-facing", default="away_from_route")
    ap.add_argument("--metric-window", type=float, default=3.0)
    ap.add_argument("--metric-mode", default=None)
    ap.add_argument("--obstacle-layer", action="store_true", help="RunSpec.obstacle_layer (eval --obstacle-layer)")
    ap.add_argument("--max-time", type=float, default=300.0)
    ap.add_argument("--frames", type=int, default=90, help="at most this many frames of the failing step")
    ap.add_argument("--steps", action="store_true", help="also print every step's direction error at its end")
    ap.add_argument("--views", default=None, metavar="PNG",
                    help="also render what the camera saw at the failing step's first, middle and last frame")
    ap.add_argument("--json", default=None, help="also write the failing step's rows and the record here")
    args = ap.parse_args(argv)
    import cv2

    cv2.setNumThreads(1)
    from splam_filter.experiments.run import run_one
    from splam_filter.experiments.spec import RunSpec

    spec = RunSpec(map=args.map, task=args.task, planner=args.planner, scorer=args.scorer, seed=args.seed,
                   slam=args.slam, camera=args.camera, max_time_s=args.max_time, start_facing=args.start_facing,
                   metric_window_m=args.metric_window, metric_mode=args.metric_mode,
                   obstacle_layer=True if args.obstacle_layer else None)
    with FrameLog() as log:
        record = run_one(spec)
    rows = failing_step(log.rows, args.frames)
    print(f"{spec.map} {spec.scorer} seed {spec.seed} {spec.slam} {spec.camera}: {record.outcome}, "
          f"{record.failure_reason} at {record.failure_time_s}; {len(log.rows)} frames judged")
    cols = ("t", "state", "map", "corrected", "keyframes", "step", "reason", "pending", "step_t_err_m",
            "step_r_err_deg", "scale", "true_step_m", "slam_step_m")
    print(" ".join(f"{c:>10}" for c in cols))
    for r in rows:
        print(" ".join(f"{str(r.get(c)):>10}" for c in cols))
    if args.steps:
        print("every step at its last judged frame (direction of SLAM's step translation against the true one, in the "
              "step-start camera frame: azimuth error = the signed angle about the camera's vertical axis from the "
              "true direction to SLAM's, elevation error + up)")
        print(" ".join(f"{c:>10}" for c in ("step", "t_end", "frames", "true_m", "slam_m", "az_err_deg", "el_err_deg",
                                            "t_err_m", "r_err_deg", "scale")))
        for r in step_summaries(log.rows):
            print(" ".join(f"{str(r.get(c)):>10}" for c in ("step", "t_end", "frames", "true_m", "slam_m", "az_err_deg",
                                                             "el_err_deg", "t_err_m", "r_err_deg", "scale")))
    if args.views and rows:
        render_views(spec, rows, args.views)
        print(f"views at t = {rows[0]['t']}, {rows[len(rows) // 2]['t']}, {rows[-1]['t']} s: {args.views}")
    if args.json:
        Path(args.json).write_text(json.dumps({"spec": json.loads(spec.key()), "outcome": record.outcome,
                                               "failure_reason": record.failure_reason,
                                               "failure_time_s": record.failure_time_s, "frames_judged": len(log.rows),
                                               "failing_step": rows, "steps": step_summaries(log.rows)},
                                              indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
