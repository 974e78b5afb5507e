"""Seeded fuzzing of filter stacks in every order (after ruckig's own input fuzzing).

    python scripts/fuzz_stacks.py [--cases 100000] [--seed 0] [--out benchmarks/results/fuzz_stacks.json]

Each case draws, from ``numpy.random.default_rng([seed, case])``: a random Q table (``QTable``, uniform
values), a threshold, a random point cloud (a wall, a box of points or nothing), a start and a goal, a
fast fake inner generator, and a stack order (``Filter<X>``, ``Filter<Filter<X>>``, ``Filter<Ruckig<X>>``,
``Ruckig<Filter<X>>``, ``Ruckig<Filter<Ruckig<X>>>``, ``Filter<Ruckig<Filter<X>>>`` and, for a few
cases, ``NavStack<Filter<X>>`` with TEB).  It plans once and checks the result:

* no NaN, time strictly increasing, the plan starts at the request's start and ends at the goal;
* limits: speed and turn rate between samples within the largest limit of the stack's parts plus 5 %:
  the recovery arcs', ruckig's (its yaw-rate cap is set), TEB's for NavStack, and the fake's own rates
  where its samples reach the output unchanged (no ruckig in the stack);
* continuity: no jump between consecutive samples larger than 0.15 m / 15 deg or the fake's own
  largest step, in particular at the committed end (the splice);
* veto honoured: a plan with a vetoed intervention commits to a prefix; that prefix -- what
  ``plan.prefix_to_execute`` gives the robot -- is the recovery arc the committing filter chose (same end
  pose within 1e-6 m / 1e-6 rad, same path), the arc is scored safe, and re-scoring it from scratch
  with that filter's scorer gives the recorded score;
* commitment consistent: ``splam_filter.testing.check_commitment`` finds nothing; no commitment without a veto;
* failures are typed and expected: a case may end in ``NoSafeActionError`` (the step is vetoed and no
  recovery arc is safe: the robot stops); any other exception -- a ``CommitmentError`` from a wrapper,
  an ``InnerGeneratorError``, an untyped one -- is a violation.

Writes a JSON result (count, violations with the first examples, outcomes, seed, wall time, machine,
date, git commit).  A script, not a timed test; ``tests/scripts/test_fuzz_stacks.py`` runs a small slice.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from splam_filter.core.errors import NoSafeActionError
from splam_filter.core.steps import feature_table
from splam_filter.core.filter import FilterConfig, NoSafePolicy, SlamSafetyFilter, Verdict
from splam_filter.core.qtable import SHAPE, QTable
from splam_filter.core.recovery import RecoveryConfig
from splam_filter.core.scorers import QTableScorer
from splam_filter.core.types import CameraModel, Goal, PerceptionState, PlanningRequest, Pose2D, camera_mount, wrap_angle
from splam_filter.core.wrapper import GeneratorWrapper, same_motion
from splam_filter.planners.ruckig_param import RuckigConfig, RuckigTimeParametrizer
from splam_filter.testing.contract import check_commitment, committing_decision
from splam_filter.testing.fakes import FakeRandomGenerator, FakeSmoothCurveGenerator, FakeStraightLineGenerator

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "fuzz_stacks.json"

ORDERS = ("Filter<X>", "Filter<Filter<X>>", "Filter<Ruckig<X>>", "Ruckig<Filter<X>>", "Ruckig<Filter<Ruckig<X>>>",
          "Filter<Ruckig<Filter<X>>>", "NavStack<Filter<X>>")
# NavStack (TEB, an IPOPT solve) is ~50x slower than the rest: a small share of the cases
ORDER_WEIGHTS = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.03])
CAMERA = CameraModel.from_fovy(640, 480, 60.0, camera_mount(0.0, 0.0, 0.3))
# ruckig bounds the yaw rate along a curved path only when asked (planners/ruckig_param.py): ask
RUCKIG = RuckigConfig(yaw_rate_max_radps=1.0)
MAX_GAP_M = 0.15
MAX_GAP_RAD = math.radians(15.0)


@dataclass(frozen=True)
class Args:
    """``cases``: how many random requests; ``seed``: the base seed; ``out``: the result file (None: not written)."""

    cases: int = 100_000
    seed: int = 0
    out: str | None = str(DEFAULT_OUT)
    progress_every: int = 5000


# ------------------------------------------------------------------ drawing
def _perception(rng: np.random.Generator, start: Pose2D) -> PerceptionState:
    kind = rng.choice(["wall", "box", "sparse", "none"], p=[0.5, 0.3, 0.15, 0.05])
    n = {"wall": int(rng.integers(50, 1500)), "box": int(rng.integers(50, 1500)), "sparse": int(rng.integers(1, 40)),
         "none": 0}[kind]
    if kind == "wall":  # a wall at a random bearing and distance
        bearing = start.yaw + rng.uniform(-math.pi, math.pi)
        d = rng.uniform(1.0, 6.0)
        lat = rng.uniform(-3.0, 3.0, n)
        c, s = math.cos(bearing), math.sin(bearing)
        pts = np.column_stack([start.x + d * c - lat * s, start.y + d * s + lat * c, rng.uniform(0.0, 2.0, n)])
    else:
        pts = np.column_stack([start.x + rng.uniform(-6, 6, n), start.y + rng.uniform(-6, 6, n), rng.uniform(0, 2, n)])
    wfc = start.world_from_base() @ CAMERA.base_from_camera_matrix()
    return PerceptionState(pts.reshape(-1, 3), wfc, CAMERA)


def _inner(rng: np.random.Generator):
    u = rng.random()
    if u < 0.45:
        return FakeStraightLineGenerator(speed_mps=float(rng.uniform(0.1, 0.5)), turn_rate_radps=float(rng.uniform(0.2, 1.0)),
                                         spacing_m=float(rng.uniform(0.02, 0.1)))
    if u < 0.65:
        return FakeRandomGenerator()
    # smooth curves: a replan joins the recovery arc without an in-place turn (no natural break for a re-timer)
    return FakeSmoothCurveGenerator(speed_mps=float(rng.uniform(0.1, 0.4)), spacing_m=float(rng.uniform(0.02, 0.08)),
                                    bend=float(rng.uniform(0.3, 1.2)))


def _filter_config(rng: np.random.Generator) -> FilterConfig:
    return FilterConfig(threshold=float(rng.uniform(-15.0, -2.0)),
                        no_safe_policy=NoSafePolicy.RAISE if rng.random() < 0.8 else NoSafePolicy.BEST_EFFORT,
                        unsafe_margin_rad=float(rng.choice([0.0, math.radians(2.0), math.radians(6.0)])))


def _table(rng: np.random.Generator) -> QTable:
    if rng.random() < 0.5:  # unstructured
        v = rng.uniform(-20.0, 0.0, SHAPE)
    else:  # the prior plus noise (realistic shape)
        v = QTable.from_reward_prior().array + rng.normal(0.0, 3.0, SHAPE)
    return QTable(v, provenance="fuzz")


_NAV = {}


def _nav_stack(g):
    from splam_filter.planners.nav_stack import NavStack, NavStackConfig
    from splam_filter.teb import TebConfig, TebOptimizer

    if "teb" not in _NAV:
        _NAV["teb"] = TebOptimizer(TebConfig(n_poses=12, min_obstacle_dist_m=0.3))
    return NavStack(g, _NAV["teb"], NavStackConfig(horizon_m=2.0, warm_start=False))


def _rates(tr) -> tuple[float, float, float, float]:
    """Largest speed, turn rate, sample gap (m) and heading step (rad) of a trajectory."""
    dt = np.diff(tr.t_s)
    ds = np.hypot(*np.diff(tr.poses[:, :2], axis=0).T)
    dyaw = np.abs(wrap_angle(np.diff(tr.poses[:, 2])))
    return float((ds / dt).max()), float((dyaw / dt).max()), float(ds.max()), float(dyaw.max())


class Recording(GeneratorWrapper):
    """Passes the fake's plans through unchanged and records their largest speed, turn rate and sample gaps."""

    def __init__(self, inner) -> None:
        super().__init__(inner)
        self.rates = np.zeros(4)

    def __repr__(self) -> str:
        return repr(self.inner)  # invisible in the stack's name

    def plan(self, request):
        p = self.call_inner(request)
        self.rates = np.maximum(self.rates, _rates(p.trajectory))
        return self.wrap_plan(p, p.trajectory)

    def carry_commitment(self, inner_plan, new_trajectory):
        return inner_plan.commit


def build(order: str, rng: np.random.Generator):
    """(generator, filters, recording inner, limits(), max sample gap) for one case.

    ``limits()`` (after planning): the largest speed and turn rate of the stack's parts -- what the fake
    inner generator produced in this case, the recovery arcs', ruckig's and (NavStack) TEB's.
    """
    inner = Recording(_inner(rng))
    rcfg = RUCKIG
    rec = RecoveryConfig()
    filters: list[SlamSafetyFilter] = []

    def F(g):
        f = SlamSafetyFilter(g, QTableScorer(_table(rng)), _filter_config(rng))
        filters.append(f)
        return f

    def R(g):
        return RuckigTimeParametrizer(g, rcfg)

    gen = {"Filter<X>": lambda: F(inner), "Filter<Filter<X>>": lambda: F(F(inner)),
           "Filter<Ruckig<X>>": lambda: F(R(inner)), "Ruckig<Filter<X>>": lambda: R(F(inner)),
           "Ruckig<Filter<Ruckig<X>>>": lambda: R(F(R(inner))), "Filter<Ruckig<Filter<X>>>": lambda: F(R(F(inner))),
           "NavStack<Filter<X>>": lambda: _nav_stack(F(inner))}[order]()
    v_lim = max(rec.speed_mps, rcfg.v_max_forward_mps, rcfg.v_max_backward_mps)
    # a recovery arc turns up to 30 deg over 1 m (yaw rate v * kappa at <= 0.3 m/s); ruckig rotates at 0.5 rad/s
    w_lim = max(rcfg.rotate_yaw_rate_radps, rec.speed_mps * rec.max_deviation_rad / rec.length_m * 2.0)
    retimed = "Ruckig" in order  # every fake plan is re-timed by ruckig before it reaches the output
    if retimed:
        w_lim = max(w_lim, rcfg.yaw_rate_max_radps or 0.0)
    gap = (MAX_GAP_M, MAX_GAP_RAD)
    if order.startswith("NavStack"):
        teb = _NAV["teb"].config
        v_lim = max(v_lim, teb.max_vel_x, teb.max_vel_x_backwards)
        w_lim = max(w_lim, teb.max_vel_theta)
        # TEB's band is coarse (n_poses over the horizon); its samples may lie further apart
        gap = (MAX_GAP_M + 4.0 * 2.0 / (teb.n_poses - 1), 3.0 * MAX_GAP_RAD)

    def limits() -> tuple[float, float, tuple[float, float]]:
        """What the output may reach: the parts' limits, and the fake's own rates and gaps where its
        samples reach the output unchanged (no ruckig in the stack)."""
        if retimed:
            return v_lim, w_lim, gap
        r = inner.rates
        return max(v_lim, r[0]), max(w_lim, r[1]), (max(gap[0], r[2]), max(gap[1], r[3]))

    return gen, filters, limits


# ------------------------------------------------------------------ checks
def check_plan(plan, req: PlanningRequest, filters, v_lim: float, w_lim: float, gap: tuple[float, float]) -> list[str]:
    f: list[str] = []
    tr = plan.trajectory
    t, P = tr.t_s, tr.poses
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(P))):
        return ["NaN or inf in the trajectory"]
    if not np.all(np.diff(t) > 0):
        f.append("time not strictly increasing")
    s = req.start
    if math.hypot(P[0, 0] - s.x, P[0, 1] - s.y) > 0.01 or abs(float(wrap_angle(P[0, 2] - s.yaw))) > math.radians(1.0):
        f.append("does not start at the request's start")
    if not req.goal.reached_by(tr.end):
        f.append(f"ends {math.hypot(P[-1, 0] - req.goal.x, P[-1, 1] - req.goal.y):.3f} m from the goal")
    ds = np.hypot(*np.diff(P[:, :2], axis=0).T)
    dyaw = np.abs(wrap_angle(np.diff(P[:, 2])))
    gap_m, gap_rad = gap
    if ds.max() > gap_m or dyaw.max() > gap_rad:
        i = int(np.argmax(np.maximum(ds / gap_m, dyaw / gap_rad)))
        f.append(f"discontinuity between samples {i} and {i + 1}: {ds[i]:.3f} m, {math.degrees(dyaw[i]):.1f} deg")
    dt = np.diff(t)
    v, w = ds / dt, dyaw / dt
    if v.max() > v_lim * 1.05:
        f.append(f"speed {v.max():.3f} m/s > {v_lim:.3f} (sample {int(np.argmax(v))})")
    if w.max() > w_lim * 1.05:
        f.append(f"turn rate {w.max():.3f} rad/s > {w_lim:.3f} (sample {int(np.argmax(w))})")
    # the commitment and the veto
    f.extend(check_commitment(plan))
    vetoed = [d for d in plan.interventions if d.vetoed]
    if plan.commit is None:
        return f
    if not vetoed:
        f.append("a commitment without a veto")
        return f
    d = committing_decision(plan)
    if d is None:
        return f  # check_commitment said so
    k = plan.commit.end_index
    if k + 1 < len(tr) and (ds[k] > gap_m or dyaw[k] > gap_rad):
        f.append("discontinuity at the committed end")
    ex = plan.prefix_to_execute(1.0)
    why = same_motion(d.recovery, ex)
    if why:
        f.append(f"executed prefix is not the chosen recovery arc: {why}")
    c = d.chosen
    if d.verdict is Verdict.VETOED_RECOVERED:
        if c is None or not c.safe or c.score < d.threshold:
            f.append("the committed arc was not scored safe")
    # re-score the arc from scratch with the committing filter's scorer
    owner = [x for x in filters if repr(x) == d.generator]
    if owner and c is not None:
        flt = owner[0]
        per = req.perception
        ft = feature_table([d.recovery], per.points_world, per.camera, flt.config.n3d, flt.config.heading_mode,
                           world_from_camera_now=per.world_from_camera)
        again = float(flt.scorer.score(ft, per)[0])
        if abs(again - c.score) > 1e-9:
            f.append(f"re-scoring the committed arc gives {again:.6g}, the filter recorded {c.score:.6g}")
    return f


def git_commit() -> dict:
    def run(*a):
        try:
            return subprocess.run(["git", "-C", str(ROOT), *a], capture_output=True, text=True, timeout=10).stdout.strip()
        except Exception:  # noqa: BLE001 - provenance is best effort
            return ""

    return {"commit": run("rev-parse", "HEAD"), "dirty": bool(run("status", "--porcelain", "--untracked-files=no"))}


def run(args: Args, printer=print) -> dict:
    git = git_commit()  # the code under test: at the start
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    outcomes: Counter = Counter()
    per_order: Counter = Counter()
    verdicts: Counter = Counter()
    violations: list[dict] = []
    n_violations = 0
    for i in range(args.cases):
        rng = np.random.default_rng([args.seed, i])
        order = str(rng.choice(ORDERS, p=ORDER_WEIGHTS / ORDER_WEIGHTS.sum()))
        per_order[order] += 1
        start = Pose2D(float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)), float(rng.uniform(-math.pi, math.pi)))
        dist, bearing = float(rng.uniform(0.3, 6.0)), float(rng.uniform(-math.pi, math.pi))
        goal = Goal(start.x + dist * math.cos(bearing), start.y + dist * math.sin(bearing))
        req = PlanningRequest(start, goal, perception=_perception(rng, start), seed=int(rng.integers(1 << 30)))
        gen, filters, limits = build(order, rng)
        msgs: list[str]
        try:
            plan = gen.plan(req)
        except NoSafeActionError:
            outcomes["raised NoSafeActionError"] += 1
            msgs = []
        except Exception as e:  # noqa: BLE001 - any other failure is a violation
            outcomes[f"raised {type(e).__name__}"] += 1
            msgs = [f"raised {type(e).__name__}: {e}"]
        else:
            vetoed = any(d.vetoed for d in plan.interventions)
            outcomes["vetoed" if vetoed else "safe"] += 1
            verdicts.update(d.verdict.value for d in plan.interventions)
            msgs = check_plan(plan, req, filters, *limits())
        if msgs:
            n_violations += 1
            if len(violations) < 50:
                violations.append({"case": i, "order": order, "generator": repr(gen), "messages": msgs})
        if args.progress_every and (i + 1) % args.progress_every == 0:
            printer(f"{i + 1:7d} cases, {n_violations} violations, {time.perf_counter() - t0:.0f} s")
    wall = time.perf_counter() - t0
    return {
        "what": "random requests through SlamSafetyFilter stacks in every order (scripts/fuzz_stacks.py)",
        "cases": args.cases, "violations": n_violations, "violation_examples": violations, "seed": args.seed,
        "outcomes": dict(outcomes), "orders": dict(per_order), "verdicts": dict(verdicts),
        "wall_time_s": wall, "cpu_time_s": time.process_time() - cpu0, "cases_per_s": args.cases / wall if wall else None,
        "date_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
                    "load_avg": os.getloadavg() if hasattr(os, "getloadavg") else None},
        "git": git, "args": asdict(args),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=Args.cases)
    ap.add_argument("--seed", type=int, default=Args.seed)
    ap.add_argument("--out", default=Args.out, help="result JSON ('' : do not write)")
    ap.add_argument("--progress-every", type=int, default=Args.progress_every)
    a = ap.parse_args(argv)
    args = Args(a.cases, a.seed, a.out or None, a.progress_every)
    res = run(args)
    print(f"{res['cases']} cases, {res['violations']} violations, {res['wall_time_s']:.0f} s wall; outcomes {res['outcomes']}")
    for v in res["violation_examples"][:5]:
        print(f"  case {v['case']} {v['order']}: {v['messages']}")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(res, indent=2, default=str))
        print(f"wrote {args.out}")
    return 0 if res["violations"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
