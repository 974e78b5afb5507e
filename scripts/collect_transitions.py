"""Collect labelled random-walk transitions: the data the learning issue's tables, thresholds and baselines use.

    python scripts/collect_transitions.py --out docs/results/transitions/training_fast_own_s1.jsonl \
        [--map training] [--profile fast] [--backend own] [--seed 1] [--episodes 100] [--max-steps 50] \
        [--max-minutes 60]

Random walks in the paper's episodic environment (:class:`~splam_filter.learning.env.StepEnv`): a random start,
a fresh SLAM per episode, then actions drawn uniformly over the collision-free ones until SLAM fails under the
step rule (:class:`~splam_filter.slam.failure.FailureRule`), the robot collides or 50 steps pass.  Episode ``e``
resets the env with seed ``seed * 100000 + e`` and draws its actions from ``default_rng(seed * 100000 + e + 7)``:
deterministic per episode with own SLAM (ORB-SLAM3 is multi-threaded and is not: the header's
``deterministic`` / ``determinism`` fields say which, and for ORB-SLAM3 ``backend_config`` records its settings:
paced to the camera rate, a fresh child process per episode, the project's DBoW2 vocabulary).  Keep collection seeds apart
from training seeds.

One JSON line per executed step (``"kind": "step"``; fields in :data:`STEP_FIELDS`) and one per episode end
(``"kind": "episode"``).  Resumable: rerun the same command; finished episodes are kept, a half-written one is
dropped and redone.  The first line (``"kind": "header"``) records the configuration, machine and commit.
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

from splam_filter.core.errors import SimulationError  # noqa: E402
from splam_filter.core.features import N3DConfig, predict_n3d, world_from_cameras  # noqa: E402
from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.learning.env import StepEnv, StepEnvConfig  # noqa: E402

#: the fields of a step record
STEP_FIELDS = (
    "episode", "step", "action", "direction", "dtheta_rad", "n3d", "n3d_ray60", "n3d_all", "n3d_ray60_all", "valid",
    "n_points_now", "failed", "reason", "absolute_failed", "step_translation_error_m", "step_rotation_error_deg",
    "frames", "overlap", "ids_before", "collision", "terminated", "truncated", "wall_s", "n3d_border31",
    "n3d_border31_all",
)
RAY = N3DConfig(max_view_angle_deg=60.0)
#: the prediction without the image border where OpenCV's ORB detects nothing (``edgeThreshold`` 31 px, own SLAM's
#: extractor): a point projected there cannot be re-detected, so it cannot be tracked.  Recorded beside the shipped
#: rule (margin 0) so its worth can be measured against the achieved overlap (files from before 2026-12-25 lack it)
BORDER = N3DConfig(margin_px=31.0)


def _backend_header(backend: str) -> dict:
    """What the header says about the backend: whether a rerun reproduces the file, and the backend's settings."""
    if backend == "own":
        return {"deterministic": True,
                "determinism": "own SLAM is single-threaded and seeded: a rerun reproduces every episode"}
    out: dict = {"deterministic": False,
                 "determinism": (f"{backend} is not seeded by this script: a rerun gives other labels for some steps"
                                 if backend != "orbslam3" else
                                 "ORB-SLAM3 is multi-threaded (tracking, local mapping, loop closing) and NOT "
                                 "deterministic: the same seed gives the same start poses and action draws, but "
                                 "poses, tracked points and so labels and later N3D values differ from run to run; "
                                 "it runs in a child process, paced to the camera rate (wall time = sim time)")}
    if backend == "orbslam3":
        from dataclasses import asdict

        from splam_filter.slam.orbslam3 import OrbSlam3Config
        from splam_filter.slam.vocabulary import shipped_vocabulary_path

        cfg = asdict(OrbSlam3Config())
        vocab = shipped_vocabulary_path()
        cfg["vocabulary"] = {"path": vocab.name, "bytes": vocab.stat().st_size,
                             "kind": "the project's own DBoW2 text vocabulary (splam_filter.slam.vocabulary)"}
        out["backend_config"] = cfg
    return out


def _load(path: Path) -> tuple[list[dict], int]:
    """Records of finished episodes and how many episodes are finished (a half-written episode is dropped)."""
    if not path.exists():
        return [], 0
    rows = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    done = {r["episode"] for r in rows if r.get("kind") == "episode"}
    keep = [r for r in rows if r.get("kind") == "header" or r.get("episode") in done]
    return keep, (max(done) + 1 if done else 0)


def export(log_path: Path, out_path: Path, *, n3d_field: str = "n3d") -> dict:
    """Write the finished episodes of a collection log as a transitions file in the schema of
    :mod:`splam_filter.learning.offline` (``n3d_field``: ``"n3d"`` or ``"n3d_ray60"``, the N3D rule to export).

    Labels are re-judged against the failure configuration in force now, where the log allows: a step that
    ended its episode with a first-step ``step_translation_error`` collected before ``min_scale_extent_m``
    was raised to 0.5 m is CENSORED (dropped: under today's rule that step would not have ended there and
    its outcome is unknown).  Returns counts."""
    rows, _ = _load(log_path)
    headers = [r for r in rows if r.get("kind") == "header"]
    h = headers[0]
    seed = int(h["seed"])
    old_extent = [r for r in headers if r["failure"].get("min_scale_extent_m", 0.5) < 0.5]
    censor_until = max((r.get("resumed_at_episode", 10**9) for r in headers[1:]
                        if r["failure"].get("min_scale_extent_m", 0.5) >= 0.5), default=10**9) if old_extent else -1
    n_out = n_censored = 0
    with out_path.open("w") as f:
        for r in rows:
            if r.get("kind") != "step":
                continue
            if (r["episode"] < censor_until and r["failed"] and r["step"] == 1
                    and r["reason"] == "step_translation_error"):
                n_censored += 1
                continue
            rec = {"episode": r["episode"], "seed": seed * 100000 + r["episode"], "step": r["step"],
                   "direction": r["direction"], "heading_change_rad": abs(r["dtheta_rad"]),
                   "n3d": float(r[n3d_field]), "failed": r["failed"],
                   "actions_n3d": [float(x) for x in r[f"{n3d_field}_all"]],
                   "actions_valid": [c == "1" for c in r["valid"]], "action": r["action"],
                   "collision": r["collision"] is not None, "map": h["map"], "backend": h["backend"],
                   "camera_profile": h["profile"], "reason": r["reason"]}
            f.write(json.dumps(rec) + "\n")
            n_out += 1
    return {"steps": n_out, "censored": n_censored, "n3d_field": n3d_field}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--export", metavar="TRANSITIONS.jsonl",
                    help="do not collect: write the finished episodes of --out in the learning.offline schema")
    ap.add_argument("--export-n3d", default="n3d", choices=["n3d", "n3d_ray60"])
    ap.add_argument("--map", default="training")
    ap.add_argument("--profile", default="fast", choices=["fast", "default"])
    ap.add_argument("--backend", default="own")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--max-steps", type=int, default=50)
    ap.add_argument("--max-minutes", type=float, default=math.inf, help="stop cleanly after the episode running then")
    args = ap.parse_args()
    out = Path(args.out)
    if args.export:
        print(export(out, Path(args.export), n3d_field=args.export_n3d))
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    rows, start_ep = _load(out)
    cfg = StepEnvConfig(map=args.map, camera_profile=args.profile, backend=args.backend,
                        max_steps_per_episode=args.max_steps)
    header = {"kind": "header", "map": args.map, "profile": args.profile, "backend": args.backend, "seed": args.seed,
              "max_steps": args.max_steps, "failure": {k: getattr(v, "value", v) for k, v in vars(cfg.failure).items()},
              "n3d": vars(cfg.n3d), "n3d_ray60": vars(RAY), "n3d_border31": vars(BORDER), "policy": "uniform over collision-free actions",
              "start_view": {k: getattr(cfg, k) for k in ("start_view_max_plain", "start_view_min_distance_m",
                                                           "start_view_tries")},
              "machine": machine_info(), "command": " ".join(sys.argv), **_backend_header(args.backend)}
    if not rows:
        rows = [header]
    elif rows[0].get("kind") == "header":
        h = rows[0]
        for k in ("map", "profile", "backend", "seed", "max_steps"):
            if h[k] != header[k]:
                raise SystemExit(f"{out} was collected with {k}={h[k]!r}, not {header[k]!r}: use another --out")
        rows.append({**header, "kind": "header", "resumed_at_episode": start_ep})
    with out.open("w") as f:  # rewrite without a half-written episode
        for r in rows:
            f.write(json.dumps(r) + "\n")
    t_begin = time.perf_counter()
    n_steps = sum(1 for r in rows if r.get("kind") == "step")
    with StepEnv(cfg) as env, out.open("a") as f:
        for ep in range(start_ep, args.episodes):
            if (time.perf_counter() - t_begin) / 60.0 > args.max_minutes:
                print(f"stopping: {args.max_minutes} min reached; rerun to resume at episode {ep}", flush=True)
                break
            seed = args.seed * 100000 + ep
            rng = np.random.default_rng(seed + 7)
            t0 = time.perf_counter()
            try:
                obs, info = env.reset(seed=seed)
                sp = info["start_pose"]
            except SimulationError as e:
                f.write(json.dumps({"kind": "episode", "episode": ep, "steps": 0, "end": "no_init", "message": str(e)}) + "\n")
                f.flush()
                continue
            steps, end = 0, "max_steps"
            while True:
                p = env.perception()
                before = env.last_slam_output
                ids_before = None if before is None or before.point_ids is None else set(before.point_ids.tolist())
                ends = env.action_set.end_poses(env.robot.odometry)
                cams = world_from_cameras(ends, env.camera_model)

                def predicted(rule):  # N3D of every action under one visibility rule (0 without points)
                    if p is None or not len(p.points_world):
                        return np.zeros(len(ends), np.int64)
                    return predict_n3d(p.points_world, cams, env.camera_model, rule,
                                       world_from_camera_now=p.world_from_camera)

                n3d_ray, n3d_border = predicted(RAY), predicted(BORDER)
                valid = np.flatnonzero(obs["valid"])
                if valid.size == 0:  # a start whose every arc collides (the env truncates only after a step)
                    end = "no_valid_action"
                    break
                a = int(rng.choice(valid))
                ts = time.perf_counter()
                obs2, reward, terminated, truncated, info = env.step(a)
                after = env.last_slam_output
                overlap = None
                if (ids_before is not None and after is not None and after.point_ids is not None
                        and after.map_id == before.map_id):
                    overlap = len(ids_before.intersection(after.point_ids.tolist()))
                steps += 1
                rec = {
                    "kind": "step", "episode": ep, "step": steps, "action": a, "direction": int(info["direction"]),
                    "dtheta_rad": float(info["dtheta_rad"]), "n3d": float(info["n3d"]), "n3d_ray60": int(n3d_ray[a]),
                    "n3d_all": [int(x) for x in obs["n3d"]], "n3d_ray60_all": [int(x) for x in n3d_ray],
                    "n3d_border31": int(n3d_border[a]), "n3d_border31_all": [int(x) for x in n3d_border],
                    "valid": "".join("1" if v else "0" for v in obs["valid"]),
                    "n_points_now": 0 if p is None else int(len(p.points_world)), "failed": bool(info["failed"]),
                    "reason": info["failure"].reason.value if info["failure"] is not None else "none",
                    "absolute_failed": bool(info["absolute_failed"]),
                    "step_translation_error_m": float(info["step_translation_error_m"]),
                    "step_rotation_error_deg": float(info["step_rotation_error_deg"]),
                    "frames": int(info["frames"]), "overlap": overlap,
                    "ids_before": None if ids_before is None else len(ids_before),
                    "collision": info.get("collision"), "terminated": bool(terminated), "truncated": bool(truncated),
                    "wall_s": round(time.perf_counter() - ts, 3),
                }
                f.write(json.dumps(rec) + "\n")
                obs = obs2
                if terminated or truncated:
                    end = info["termination"] or info["truncation"]
                    break
            n_steps += steps
            f.write(json.dumps({"kind": "episode", "episode": ep, "steps": steps, "end": end,
                                "start_pose": [sp.x, sp.y, sp.yaw],
                                "wall_s": round(time.perf_counter() - t0, 2)}) + "\n")
            f.flush()
            print(f"episode {ep}: {steps} steps, end {end}, {time.perf_counter() - t0:.0f} s; {n_steps} steps in all",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
