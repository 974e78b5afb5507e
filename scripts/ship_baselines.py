"""Ship the SVM, N3D and NBV baselines: fitted / calibrated on the same labelled transitions and split as the Q table.

    python scripts/ship_baselines.py [docs/results/transitions/training_fast_own_s7s8.transitions.jsonl]
        [--svm splam_filter/data/baselines/svm_own_fast.npz] [--nbv splam_filter/data/baselines/nbv_own_fast.json]
        [--n3d splam_filter/data/baselines/n3d_own_fast.json]
        [--replay-log docs/results/transitions/training_fast_own_s7s8.nbv_replay.jsonl] [--only svm|n3d|nbv]
        [--seed 0] [--fractions 0.6,0.2,0.2] [--min-safe-acceptance 0.8] [--max-minutes M]

The split is the one ``scripts/learning_report.py --save-table`` made the shipped Q table with: by episode,
``--fractions`` seeded by ``--seed`` (:func:`splam_filter.learning.offline.split_episodes`).  Then:

* ``svm``: :func:`splam_filter.learning.baselines.fit_svm` on the TRAIN part (collisions excluded; C and gamma by
  Monte Carlo cross-validation grouped by episode, ``--cv-splits`` 10), its threshold chosen on the CALIBRATION part by the
  paper's FP-first rule (:mod:`splam_filter.learning.calibration`); written as an ``SvmModel`` ``.npz`` (arrays
  only, no pickle) whose ``info`` JSON holds the metadata (:data:`splam_filter.core.shipped.BASELINE_FIELDS`);
* ``n3d``: N3D alone (:class:`~splam_filter.core.scorers.N3DScorer`), nothing fitted; its point threshold chosen
  on the CALIBRATION part by the same rule; written as JSON (threshold + metadata);
* ``nbv``: the NBV score needs the SLAM map and pose, which the transitions do not carry, so every CALIBRATION
  episode is driven again in :class:`~splam_filter.learning.env.StepEnv` (own SLAM is deterministic given the
  episode's seed; :mod:`splam_filter.learning.replay`), each logged action scored by
  :class:`~splam_filter.core.scorers.NbvScorer` (default :class:`~splam_filter.core.scorers.NbvConfig`) before it
  is driven; the replay log is kept (one JSON line per step, resumable per episode) and the threshold is chosen
  on it by the same rule, with the replay's labels; the agreement of the replay with the log is recorded.
  Under ``--max-minutes`` the episodes are replayed shortest first and the threshold is chosen on those replayed
  (the metadata says how many of the calibration part; rerun to complete it).

Nothing is hard-coded: every number comes from the input file and the replay.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from splam_filter.core.features import N3DConfig  # noqa: E402
from splam_filter.core.qtable import N3D_MAX, camera_profile_dict  # noqa: E402
from splam_filter.learning.calibration import ThresholdRule, choose_threshold, roc_auc  # noqa: E402
from splam_filter.learning.offline import episodes, read_transitions, split_episodes, step_batch  # noqa: E402

DEFAULT_TRANSITIONS = ROOT / "docs" / "results" / "transitions" / "training_fast_own_s7s8.transitions.jsonl"
DATA = ROOT / "splam_filter" / "data" / "baselines"


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _rel(p: Path) -> str:
    try:
        return str(Path(p).resolve().relative_to(ROOT))
    except ValueError:
        return str(p)


def common_metadata(records, parts, args, transitions: Path, part: str) -> dict:
    """What every shipped baseline records (the data, the split, the camera, the N3D rule, the rule, the commit)."""
    from splam_filter.demo import machine_info

    profiles = sorted({r.camera_profile for r in records if r.camera_profile})
    backends = sorted({r.backend for r in records if r.backend})
    maps = sorted({r.map for r in records if r.map})
    if len(profiles) != 1 or profiles[0] not in ("fast", "default"):
        raise SystemExit(f"ship_baselines: the transitions must come from one camera profile, got {profiles}")
    if len(backends) != 1:
        raise SystemExit(f"ship_baselines: the transitions must come from one SLAM backend, got {backends}")
    from splam_filter.sim.world import CameraConfig

    cam = (CameraConfig.fast() if profiles[0] == "fast" else CameraConfig.default()).camera_model()
    names = ("train", "calibration", "test")
    return {
        "data": {"file": _rel(transitions), "sha256": _sha256(transitions), "steps": len(records),
                 "episodes": len(episodes(records)), "maps": maps},
        "split": {"by": "episode", "fractions": list(args.fractions), "seed": args.seed, "used": part,
                  **{n: {"episodes": len({r.episode_key for r in p}), "steps": len(p),
                         "failures": int(sum(r.failed for r in p))} for n, p in zip(names, parts)}},
        "slam_backend": backends[0], "map": ",".join(maps),
        "camera_profile": camera_profile_dict(cam, profiles[0]), "n3d_config": asdict(N3DConfig()),
        "threshold_rule": ThresholdRule(min_safe_acceptance=args.min_safe_acceptance).describe(),
        "machine": machine_info(), "command": " ".join(["scripts/ship_baselines.py", *sys.argv[1:]]),
    }


def ship_svm(records, parts, args, transitions: Path) -> dict:
    from splam_filter.learning.baselines import fit_svm

    train_p, calib_p = parts[0], parts[1]
    tr = [r for r in train_p if not r.collision]
    cal = [r for r in calib_p if not r.collision]
    keys = sorted({r.episode_key for r in tr})
    t0 = time.perf_counter()
    fit = fit_svm([r.direction for r in tr], [r.heading_change_rad for r in tr], [r.n3d for r in tr],
                  [r.failed for r in tr], seed=args.seed, groups=[keys.index(r.episode_key) for r in tr], n_splits=args.cv_splits,
                  n3d_cap=N3D_MAX)
    rule = ThresholdRule(min_safe_acceptance=args.min_safe_acceptance)
    sc = np.asarray(fit.scorer.score(step_batch(cal), None), dtype=float)
    y = np.array([r.failed for r in cal], dtype=bool)
    choice = choose_threshold(sc, y, rule)
    meta = {**common_metadata(records, parts, args, transitions, "train (fit), calibration (threshold)"),
            "kind": "svm", "fit": json.loads(fit.scorer.model.info), "threshold": float(choice.threshold),
            "calibration": {**choice.to_dict(), "auc": None if math.isnan(roc_auc(sc, y)) else float(roc_auc(sc, y))},
            "fit_wall_s": round(time.perf_counter() - t0, 1)}
    from splam_filter.core.scorers import SvmModel

    m = fit.scorer.model
    model = SvmModel(m.support_vectors, m.dual_coef, m.intercept, m.gamma, m.mean, m.scale, m.n3d_cap,
                     json.dumps(meta, default=str))
    path = model.save(args.svm)
    print(f"svm: C={fit.C:g} gamma={fit.gamma:g} CV AUC {fit.cv_auc:.3f} +- {fit.cv_auc_std:.3f} on {fit.n_train} train "
          f"steps ({fit.n_failed} failures); threshold {choice.threshold:.4f} on {len(cal)} calibration steps "
          f"({int(y.sum())} failures); wrote {path}", flush=True)
    return meta


def ship_n3d(records, parts, args, transitions: Path) -> dict:
    """The N3D baseline: nothing to fit, its point threshold chosen on the CALIBRATION part by the same rule."""
    from splam_filter.core.scorers import N3DScorer

    cal = [r for r in parts[1] if not r.collision]
    rule = ThresholdRule(min_safe_acceptance=args.min_safe_acceptance)
    sc = np.asarray(N3DScorer().score(step_batch(cal), None), dtype=float)
    y = np.array([r.failed for r in cal], dtype=bool)
    choice = choose_threshold(sc, y, rule)
    meta = {**common_metadata(records, parts, args, transitions, "calibration (threshold)"),
            "kind": "n3d", "version": 1, "threshold": float(choice.threshold),
            "calibration": {**choice.to_dict(), "auc": None if math.isnan(roc_auc(sc, y)) else float(roc_auc(sc, y))}}
    path = _write_json(Path(args.n3d), meta)
    print(f"n3d: threshold {choice.threshold:g} points on {len(cal)} calibration steps ({int(y.sum())} failures); "
          f"wrote {path}", flush=True)
    return meta


def _write_json(path: Path, meta: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(meta, indent=1, default=str) + "\n")
    return path


def _read_replay(path: Path) -> list[dict]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break  # a torn last line: dropped (its episode is redone)
    return rows


def replay_nbv(eps: dict, records, log: Path, transitions: Path, max_minutes: float) -> None:
    """Replay the episodes ``eps`` (key -> logged steps) not yet in ``log``, appending each replayed step's NBV
    score and label and one agreement row per episode (resumable: a half-replayed episode is redone)."""
    from splam_filter.core.scorers import NbvConfig, NbvScorer
    from splam_filter.demo import machine_info
    from splam_filter.learning.env import StepEnv, StepEnvConfig
    from splam_filter.learning.replay import replay_agreement, replay_episode

    calib = eps
    rows = _read_replay(log)
    done = {(r["seed"], r["episode"]) for r in rows if r["kind"] == "episode"}
    keep = [r for r in rows if r["kind"] == "header" or (r["seed"], r["episode"]) in done]  # drop a half-replayed one
    log.parent.mkdir(parents=True, exist_ok=True)
    if not keep:
        keep = [{"kind": "header", "seed": -1, "episode": -1, "transitions": _rel(transitions),
                 "nbv_config": _nbv_config_dict(NbvConfig()), "machine": machine_info()}]
    log.write_text("".join(json.dumps(r) + "\n" for r in keep))
    prof = sorted({r.camera_profile for r in records})[0]
    backend = sorted({r.backend for r in records})[0]
    mp = sorted({r.map for r in records})[0]
    max_steps = max(r.step for r in records)
    scorer = NbvScorer(NbvConfig())
    t0 = time.perf_counter()
    # shortest logged episode first: under a time budget the replay covers as many episodes (and, since an
    # episode ends at its failure or the cap, as many failures) as it can; the order does not change a score
    todo = sorted((k for k in calib if (k[2], k[3]) not in done), key=lambda k: (len(calib[k]), k))
    if keep[0].get("nbv_config") != _nbv_config_dict(NbvConfig()):
        raise SystemExit(f"{log} was replayed with another NbvConfig; move it away to replay again")
    if todo:
        with StepEnv(StepEnvConfig(map=mp, camera_profile=prof, backend=backend,
                                   max_steps_per_episode=max(50, max_steps))) as env, log.open("a") as f:
            for key in todo:
                if (time.perf_counter() - t0) / 60 > max_minutes:
                    print("nbv: time budget reached; using the episodes replayed so far (rerun to resume)", flush=True)
                    break
                te = time.perf_counter()
                steps = calib[key]
                rep = replay_episode(env, steps, scorer)
                for s in rep:
                    f.write(json.dumps({"kind": "step", **s.to_json()}) + "\n")
                agree = replay_agreement(rep, len(steps))
                f.write(json.dumps({"kind": "episode", "seed": key[2], "episode": key[3], **agree,
                                    "wall_s": round(time.perf_counter() - te, 1)}) + "\n")
                f.flush()
                print(f"nbv replay episode {key[3]}: {agree}, {time.perf_counter() - te:.0f} s", flush=True)


def ship_nbv(records, parts, args, transitions: Path) -> dict | None:
    from splam_filter.core.scorers import NbvConfig
    from splam_filter.learning.replay import ReplayedStep

    calib = episodes(parts[1])
    log = Path(args.replay_log)
    replay_nbv(calib, records, log, transitions, args.max_minutes)
    rows = _read_replay(log)
    st = [ReplayedStep(**{k: v for k, v in r.items() if k != "kind"}) for r in rows if r["kind"] == "step"]
    eps = [r for r in rows if r["kind"] == "episode"]
    usable = [s for s in st if not s.collision]
    sc = np.array([s.score for s in usable])
    y = np.array([s.failed for s in usable], dtype=bool)
    rule = ThresholdRule(min_safe_acceptance=args.min_safe_acceptance)
    choice = choose_threshold(sc, y, rule)
    agreement = {k: int(sum(e[k] for e in eps)) for k in ("steps_replayed", "steps_logged", "labels_differ",
                                                          "n3d_differ", "failures_replayed", "failures_logged")}
    agreement["max_n3d_abs_diff"] = float(max((e["max_n3d_abs_diff"] for e in eps), default=0.0))
    if not usable or not y.any() or y.all():
        print(f"nbv: {len(usable)} replayed steps with {int(y.sum())} failures: too few to calibrate; rerun to "
              "replay more", flush=True)
        return None
    complete = len(eps) == len(calib)
    meta = {**common_metadata(records, parts, args, transitions, "calibration (replayed)"),
            "kind": "nbv", "version": 1, "nbv_config": _nbv_config_dict(NbvConfig()),
            "threshold": float(choice.threshold),
            "calibration": {**choice.to_dict(), "auc": None if math.isnan(roc_auc(sc, y)) else float(roc_auc(sc, y)),
                            "labels": "the replay's (SLAM failed during the replayed step)"},
            "replay": {"log": _rel(log), "sha256": _sha256(log), "episodes": len(eps),
                       "calibration_episodes": len(calib), "complete": complete,
                       "order": "shortest logged episode first", **agreement}}
    if not complete:
        meta["split"]["used"] = (f"calibration (replayed: {len(eps)} of {len(calib)} episodes, "
                                 f"{agreement['steps_replayed']} of {len(parts[1])} steps)")
    out = _write_json(Path(args.nbv), meta)
    print(f"nbv: threshold {choice.threshold:.3f} on {len(usable)} replayed calibration steps ({int(y.sum())} failures); "
          f"replay agreement {agreement}; wrote {out}", flush=True)
    return meta


def _nbv_config_dict(c) -> dict:
    d = asdict(c)
    return {**d, "n3d": asdict(c.n3d)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("transitions", nargs="?", default=str(DEFAULT_TRANSITIONS))
    ap.add_argument("--svm", default=str(DATA / "svm_own_fast.npz"))
    ap.add_argument("--nbv", default=str(DATA / "nbv_own_fast.json"))
    ap.add_argument("--n3d", default=str(DATA / "n3d_own_fast.json"))
    ap.add_argument("--replay-log", default=None, help="default: next to the transitions, .nbv_replay.jsonl")
    ap.add_argument("--only", choices=["svm", "n3d", "nbv"], default=None)
    ap.add_argument("--seed", type=int, default=0, help="seed of the episode split (the Q table's: 0)")
    ap.add_argument("--fractions", default="0.6,0.2,0.2")
    ap.add_argument("--min-safe-acceptance", type=float, default=0.8)
    ap.add_argument("--max-minutes", type=float, default=math.inf, help="stop the NBV replay after the episode running")
    ap.add_argument("--cv-splits", type=int, default=10, help="Monte Carlo cross-validation splits of the SVM fit")
    args = ap.parse_args(argv)
    args.fractions = [float(x) for x in args.fractions.split(",")]
    tpath = Path(args.transitions)
    if args.replay_log is None:
        args.replay_log = str(tpath.with_name(tpath.name.replace(".transitions.jsonl", "") + ".nbv_replay.jsonl"))
    records = read_transitions(tpath)
    parts = split_episodes(records, args.fractions, seed=args.seed)
    if args.only in (None, "svm"):
        ship_svm(records, parts, args, tpath)
    if args.only in (None, "n3d"):
        ship_n3d(records, parts, args, tpath)
    if args.only in (None, "nbv"):
        if ship_nbv(records, parts, args, tpath) is None:
            return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
