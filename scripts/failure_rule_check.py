"""Check the failure rules on the scripted drives: the step rule must flag the plain-wall turn and stay quiet on
the whole reference loop, for both backends.  Writes docs/results/failure_rule.json (merged per profile).

    python scripts/failure_rule_check.py [--profile fast|default] [--backends own,orbslam3] [--runs 1]

Per backend, drive and run: the first failure under the step rule (the default) and under the absolute rule
(both judged on the same frames: every verdict carries both rules' errors), and the largest step errors
(translation, rotation) seen on frames that were tracked and judged (not waiting for a map correction), with
their 99th percentiles; the times at which the
backend reported a map correction, the step-error jumps such a correction absorbed and how many frames each
waited for it (``FailureConfig.correction_wait_frames``), and the frames of the first failing step.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from splam_filter.demo import machine_info, make_backend  # noqa: E402
from splam_filter.sim.drives import DRIVES  # noqa: E402
from splam_filter.sim.maps import load_map  # noqa: E402
from splam_filter.sim.robot import DiffDriveRobot  # noqa: E402
from splam_filter.sim.world import CameraConfig, World  # noqa: E402
from splam_filter.slam.failure import FailureConfig, FailureMonitor, FailureRule  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def check_drive(world: World, drive, backend_name: str, seed: int, config: FailureConfig) -> dict:
    robot = DiffDriveRobot(world, start=drive.trajectory.start)
    backend = make_backend(backend_name, world.camera_model(), seed=seed)
    mon = FailureMonitor(config)
    first = {"step": None, "absolute": None}
    st, sr = [], []
    trace = []  # per frame: (t, state, map_id, map_corrected, step index, step t err, step r err): the context of a jump
    corrections = []
    lags = []  # frames a step-error jump waited before the correction flag absorbed it (FailureConfig.correction_wait_frames)
    pending_run = 0
    n = 0
    t0 = time.perf_counter()
    try:
        for fr in robot.drive(drive.trajectory, np.random.default_rng(seed)):
            out = backend.track(fr.image, fr.timestamp_s)
            v = mon.update(out, fr.world_from_camera)
            n += 1
            t_rel = v.timestamp_s - float(drive.trajectory.t_s[0])
            if out.map_corrected:
                corrections.append(round(t_rel, 3))
                if pending_run:
                    lags.append(pending_run)
            pending_run = pending_run + 1 if v.pending_correction else 0
            trace.append((round(t_rel, 3), out.tracking.value, int(out.map_id), bool(out.map_corrected), v.step_index,
                          None if not v.step_scaled else round(v.step_translation_error_m, 4),
                          None if math.isnan(v.step_rotation_error_deg) else round(v.step_rotation_error_deg, 3)))
            if v.step_scaled and not v.pending_correction:  # a pending jump counts once the wait ends
                st.append(v.step_translation_error_m)
            if not math.isnan(v.step_rotation_error_deg) and not v.pending_correction:
                sr.append(v.step_rotation_error_deg)
            for rule, key in ((FailureRule.STEP, "step"), (FailureRule.ABSOLUTE, "absolute")):
                if first[key] is None and v.failed_under(config, rule):
                    reason = v.reason.value if v.reason.value in ("lost", "not_initialized") else (
                        ("step_translation_error" if v.step_scaled and v.step_translation_error_m
                         > config.max_step_translation_error_m else "step_rotation_error") if key == "step" else
                        ("position_error" if v.aligned and v.position_error_m > config.max_position_error_m
                         else "angle_error"))
                    first[key] = {"reason": reason, "time_s": v.timestamp_s - float(drive.trajectory.t_s[0]),
                                  "frame": v.frame_index}
    finally:
        backend.close()

    def stats(a: list[float]) -> dict:
        if not a:
            return {"max": None, "p99": None, "median": None, "n": 0}
        x = np.asarray(a)
        return {"max": float(x.max()), "p99": float(np.percentile(x, 99)), "median": float(np.median(x)), "n": len(a)}

    around = []
    if first["step"] is not None:  # the frames of the failing step and the 30 after it
        k = int(first["step"]["frame"])
        step = trace[k][4] if k < len(trace) else None
        lo = next((i for i, r in enumerate(trace) if r[4] == step), max(0, k - 60))
        around = [dict(zip(("t_s", "state", "map_id", "map_corrected", "step", "step_t_err_m", "step_r_err_deg"), r))
                  for r in trace[max(lo, k - 150):k + 31]]
    return {"seed": seed, "frames": n, "map_corrections_s": corrections, "absorbed_jumps": mon.absorbed_jumps,
            "absorbed_jump_lags_frames": lags, "failing_step_frames": around, "wall_s": time.perf_counter() - t0, "first_failure_step_rule": first["step"],
            "first_failure_absolute_rule": first["absolute"], "step_translation_error_m": stats(st),
            "step_rotation_error_deg": stats(sr), "steps": mon.step_index}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="fast", choices=["fast", "default"])
    ap.add_argument("--backends", default="own,orbslam3")
    ap.add_argument("--drives", default="reference_loop,plain_wall_turn")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--out", default=str(REPO / "docs" / "results" / "failure_rule.json"))
    args = ap.parse_args()
    config = FailureConfig()
    out_path = Path(args.out)
    res = json.loads(out_path.read_text()) if out_path.exists() else {}
    spec = load_map("training")
    camera = CameraConfig.fast() if args.profile == "fast" else CameraConfig.default()
    entry = res.setdefault("profiles", {}).setdefault(args.profile, {})
    entry["camera"] = [camera.width_px, camera.height_px, camera.rate_hz]
    entry["config"] = {k: (v.value if hasattr(v, "value") else v) for k, v in vars(config).items()}
    with World.from_spec(spec, camera=camera) as world:
        for dname in args.drives.split(","):
            drive = DRIVES[dname](spec)
            d = entry.setdefault("drives", {}).setdefault(dname, {"events_s": dict(drive.events_s),
                                                                  "duration_s": drive.trajectory.duration_s,
                                                                  "length_m": drive.trajectory.length_m})
            for b in [x for x in args.backends.split(",") if x]:
                runs = [check_drive(world, drive, b, seed, config) for seed in range(args.runs)]
                d.setdefault("backends", {})[b] = runs
                for r in runs:
                    print(f"{args.profile} {dname} {b} seed {r['seed']}: step rule {r['first_failure_step_rule']}, "
                          f"absolute rule {r['first_failure_absolute_rule']}, step err max "
                          f"{r['step_translation_error_m']['max']} m / {r['step_rotation_error_deg']['max']} deg "
                          f"(p99 {r['step_translation_error_m']['p99']} / {r['step_rotation_error_deg']['p99']}), "
                          f"{r['steps']} steps, corrections at {r['map_corrections_s']} s, jumps absorbed "
                          f"{r['absorbed_jumps']} (waited {r['absorbed_jump_lags_frames']} frames), "
                          f"{r['wall_s']:.0f} s", flush=True)
                entry["machine"] = machine_info()
                out_path.parent.mkdir(parents=True, exist_ok=True)
                out_path.write_text(json.dumps(res, indent=2, default=str))
    print(f"wrote {out_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
