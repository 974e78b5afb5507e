"""The SLAM safety filter: a trajectory generator that wraps any trajectory generator.

The paper's action filter (Prasad et al. 2018, "Navigation Overview"): the
immediate next part of the planned trajectory is parametrised as a
state-action pair and scored; if the score (the Q value) is below a
threshold the step is vetoed, recovery arcs (1 m, forward or backward, up to
30 deg to either side) are scored, the safe one that best aligns the robot
with the global path is executed -- unless it is too close to an unsafe one,
then the safe one with the best score -- and the planner replans from the
recovery's end.

:class:`SlamSafetyFilter` *is* a :class:`~splam_filter.core.protocols.TrajectoryGenerator`,
so filters stack (``SlamSafetyFilter<SlamSafetyFilter<Ruckig<Bernstein>>>``).
It is a :class:`~splam_filter.core.wrapper.GeneratorWrapper` (checked inner
calls, ``inner`` / ``unwrapped``, the stack in its repr, the commitment contract).
Every intervention is recorded: each call appends one :class:`FilterDecision`
to ``Plan.interventions`` and emits it on the hub as ``filter.decision``.

``Plan.interventions`` describes the returned trajectory, innermost first;
``Plan.commit`` says what the robot must execute:

* SAFE / UNSCORED: the inner plan's interventions, then this filter's; the
  trajectory is the inner one, the very same object, and the inner plan's
  commitment (if any) is kept.
* vetoed: the replanned plan's interventions (their recovery arcs moved onto
  the spliced trajectory's timeline), then this filter's.  The interventions
  of the discarded inner plan are kept in ``FilterDecision.superseded``.  The
  returned trajectory is ``recovery.then(replan)`` and ``Plan.commit`` is the
  recovery arc (samples ``0..len(recovery) - 1``): the paper's robot executes
  the recovery, then plans again.  With stacked filters the first arc on the
  trajectory is committed -- the outermost vetoing filter's, which runs first.

Scoring: a step is safe iff ``score >= threshold`` (and, if set, its heading
change is at most ``max_step_heading_change_rad``).  Scorers get the steps as
one :class:`~splam_filter.core.steps.StepBatch` (the feature arrays, the
filter's ``FilterConfig.n3d`` as ``n3d_config`` -- so a Q table trained with
another N3D configuration is refused, see
:class:`~splam_filter.core.scorers.QTableScorer` -- and each step's trajectory
on first access); a scorer that raises, returns NaN or the wrong number of scores is a
:class:`~splam_filter.core.errors.ScorerError` -- never a silent pass.

Alignment with the global path (our definition; the paper gives none):
``cost = distance(candidate end, path) + w * |wrap(candidate end yaw - path yaw
at alignment_lookahead_m)|``, with the path the inner generator's (vetoed)
trajectory up to ``2 * alignment_lookahead_m + recovery length`` of arc length
and ``w = alignment_heading_weight_m_per_rad`` (1 m per rad by default).
"Too close to an unsafe candidate": an unsafe candidate in the same direction
whose deviation differs by at most ``unsafe_margin_rad`` (2 deg, i.e. an
adjacent arc, by default).  What replaces a discarded choice is
``FilterConfig.near_unsafe_choice``: by default the best-aligned safe arc that
is not too close to an unsafe one (``NearUnsafeChoice.ALIGNED_MARGIN``); the
paper's literal "best Q value" (``BEST_SCORE``) made Table 1 runs back off and
retry the same vetoed turn (see :class:`NearUnsafeChoice`).

Imports numpy only.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import math
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Callable, Sequence

import numpy as np

from splam_filter.core.errors import (
    CommitmentError,
    ConfigError,
    InnerGeneratorError,
    InvalidInputError,
    NoSafeActionError,
    PlanningError,
    ScorerError,
)
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.features import N3DConfig, PreparedPoints, prepared_points
from splam_filter.core.steps import HeadingMode, StepBatch, StepFeatures, cut_step, feature_table
from splam_filter.core.protocols import StepScorer, TrajectoryGenerator
from splam_filter.core.wrapper import GeneratorWrapper
from splam_filter.core.recovery import RecoveryCandidate, RecoveryConfig, RejectedCandidate, Validity, recovery_set
from splam_filter.core.types import (
    Commitment,
    Direction,
    PerceptionState,
    Plan,
    PlanningRequest,
    TrackingState,
    Trajectory,
    wrap_angle,
)

EVENT_DECISION = Kinds.FILTER_DECISION
EVENT_REPLAN_FAILED = Kinds.FILTER_REPLAN_FAILED


class Verdict(Enum):
    SAFE = "safe"  # the inner plan's next step scored at or above the threshold: returned unchanged
    VETOED_RECOVERED = "vetoed_recovered"  # vetoed; a safe recovery arc then a replan
    VETOED_NO_SAFE = "vetoed_no_safe"  # vetoed and no safe recovery (raised, or best effort executed)
    UNSCORED = "unscored"  # no perception state: passed through without a score
    PASSED_STUCK = "passed_stuck"  # unsafe, but the loop vetoed from this place too often already: let through


class NoSafePolicy(Enum):
    """What to do when the step is vetoed and no recovery candidate is safe."""

    RAISE = "raise"  # default: raise NoSafeActionError carrying the decision (the robot should stop)
    BEST_EFFORT = "best_effort"  # execute the highest-scoring candidate, verdict VETOED_NO_SAFE


class ReplanFailurePolicy(Enum):
    """What to do when the inner planner cannot plan from the chosen recovery arc's end."""

    ARC_ONLY = "arc_only"  # default: return the recovery arc alone, committed; the robot runs it and plans again
    RAISE = "raise"  # re-raise the inner PlanningError (after the filter.replan_failed event)


class NearUnsafeChoice(Enum):
    """What replaces the best-aligned safe recovery arc when it lies too close to an unsafe one.

    The paper: "If the chosen pose is too close to the unsafe ones, it is discarded and the pose with the best
    Q value is chosen" (``BEST_SCORE``).  Measured in Table 1 with own SLAM (map3, q, seed 0, a 300 s run that
    never reached its goal): the best Q value is nearly always the straight backward arc -- retreating along the
    arrival path keeps every mapped point in view --, so the robot backed off 1 m, the planner asked for the
    same vetoed turn again, and the run became a limit cycle (44 recoveries, most of them straight back).
    ``ALIGNED_MARGIN`` (the default) keeps the paper's intent -- never execute a safe arc that borders an unsafe
    one -- and its first criterion -- alignment with the global path --: the best-aligned safe arc that is not
    too close to an unsafe one; only when every safe arc is too close does it fall back to the paper's rule.
    """

    ALIGNED_MARGIN = "aligned_margin"  # default: the best-aligned safe arc not next to an unsafe one
    BEST_SCORE = "best_score"  # the paper's literal rule: the safe arc with the best score among the others


class NoPerceptionPolicy(Enum):
    """What to do without a perception state (None, or SLAM not initialised yet)."""

    PASS_THROUGH = "pass_through"  # default: return the inner plan, recorded as UNSCORED
    RAISE = "raise"  # raise ScorerError


@dataclass(frozen=True)
class FilterConfig:
    """Configuration of :class:`SlamSafetyFilter`.

    ``threshold``: a step is safe iff its score >= threshold.  -10 is the
    paper's value for PTAM with its learned table (it was tuned per SLAM
    system; with :class:`~splam_filter.core.scorers.N3DScorer` use a point count).
    ``step_length_m``: 1.0, the paper's step.  ``recovery``: the paper's arcs.
    ``heading_mode``: which heading change is scored (see
    :mod:`splam_filter.core.steps`; default the maximum deviation within the step).
    ``max_step_heading_change_rad``: None by default (the scorer decides:
    :class:`~splam_filter.core.scorers.QTableScorer` scores turns beyond the
    table's 30 deg as -inf, i.e. the worst score, and so keeps the rule "a
    filter whose scorer accepts everything changes nothing").  Set it (e.g.
    ``radians(30)``, the paper's "detrimental for SLAM" limit) to veto larger
    turns whatever the scorer says -- useful with the N3D baseline.
    ``unsafe_margin_rad``, ``alignment_lookahead_m``,
    ``alignment_heading_weight_m_per_rad``, ``near_unsafe_choice``: the choice rule (module docstring,
    :class:`NearUnsafeChoice`).
    ``max_vetoes_at_pose``: the way out of a limit cycle (ours; the paper has none).  A veto sends the robot
    on a recovery arc, the planner replans from its end -- and may bring the robot back to where the same
    motion was vetoed: in Table 1 with own SLAM (map2, q, seed 0) the robot went back and forth between two
    poses 1 m apart eleven times, every forward step vetoed at the same pose (N3D 0-74), until SLAM failed on
    the way.  The filter stays a pure function of the request: the closed loop counts, per place, the cycles
    that ended in a veto and passes the count as ``PlanningRequest.vetoes_here`` (the navigator does, within
    ``NavigatorConfig.stuck_radius_m`` / ``stuck_yaw_rad``); an unsafe step planned from a place vetoed
    ``max_vetoes_at_pose`` times already is let through, recorded as ``Verdict.PASSED_STUCK`` -- the robot
    takes the risk the naive planner takes rather than oscillate until the time limit.  None (default): never.
    Measured on that run: with 2 the robot took the vetoed step at its third visit and SLAM failed on it at
    32.4 s (step translation error; the naive run was lost at 34.6 s), against 103 s of oscillation without --
    the table was right about that step, and letting it through wins nothing there, so it is off by default;
    the way out that would help is a planner told to avoid the vetoed motion (not built yet).
    ``no_safe_policy``: RAISE by default.  ``no_perception_policy``:
    PASS_THROUGH by default (recorded as UNSCORED).  ``replan_failure_policy``: ARC_ONLY by default --
    when the inner planner cannot plan from the recovery's end (it is asked to continue in the arc's
    direction, so a backward arc asks for a backward plan), the plan is the recovery arc alone, committed
    and recorded (``Plan.info["replan_error"]``, the ``filter.replan_failed`` event): the paper's robot
    executes the recovery and then plans again, from where it is and in either direction.  With RAISE
    (the earlier behaviour) every such case ended a navigation run as PLANNING_FAILED: Table 1 with own
    SLAM on map1, both nbv runs, after the first recovery.
    ``check_recovery_collisions``: drop recovery arcs that collide in the
    request's grid (robot radius + clearance from ``recovery``).
    ``max_alignment_residual_m``: a perception state whose SLAM-to-world
    alignment residual exceeds this is treated as no perception (the
    ``no_perception_policy`` applies); None (default): not checked.
    ``start_tolerance_m`` / ``start_tolerance_rad``: how far the inner
    trajectory may start from the request's start (at most the splice
    tolerance of ``Trajectory.then``: 1 cm, 1 deg).
    """

    threshold: float = -10.0
    step_length_m: float = 1.0
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    n3d: N3DConfig = field(default_factory=N3DConfig)
    heading_mode: HeadingMode = HeadingMode.MAX_DEVIATION
    max_step_heading_change_rad: float | None = None
    unsafe_margin_rad: float = math.radians(2.0)
    alignment_lookahead_m: float = 1.0
    alignment_heading_weight_m_per_rad: float = 1.0
    near_unsafe_choice: NearUnsafeChoice = NearUnsafeChoice.ALIGNED_MARGIN
    max_vetoes_at_pose: int | None = None
    no_safe_policy: NoSafePolicy = NoSafePolicy.RAISE
    no_perception_policy: NoPerceptionPolicy = NoPerceptionPolicy.PASS_THROUGH
    replan_failure_policy: ReplanFailurePolicy = ReplanFailurePolicy.ARC_ONLY
    check_recovery_collisions: bool = True
    max_alignment_residual_m: float | None = None
    start_tolerance_m: float = 0.01
    start_tolerance_rad: float = math.radians(1.0)

    def __post_init__(self) -> None:
        def num(name: str, lo: float, strict: bool) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (v <= lo if strict else v < lo):
                raise ConfigError(f"FilterConfig.{name} must be a finite number {'>' if strict else '>='} {lo}, got {v!r}")

        num("threshold", -math.inf, True)
        num("step_length_m", 0.0, True)
        if self.max_step_heading_change_rad is not None:
            num("max_step_heading_change_rad", 0.0, True)
        num("unsafe_margin_rad", 0.0, False)
        num("alignment_lookahead_m", 0.0, True)
        num("alignment_heading_weight_m_per_rad", 0.0, False)
        num("start_tolerance_m", 0.0, False)
        num("start_tolerance_rad", 0.0, False)
        m = self.max_vetoes_at_pose
        if m is not None and (isinstance(m, bool) or not isinstance(m, int) or m < 1):
            raise ConfigError(f"FilterConfig.max_vetoes_at_pose must be an integer >= 1 or None, got {m!r}")
        if self.max_alignment_residual_m is not None:
            num("max_alignment_residual_m", 0.0, False)
        for name, typ in (("recovery", RecoveryConfig), ("n3d", N3DConfig), ("heading_mode", HeadingMode),
                          ("near_unsafe_choice", NearUnsafeChoice),
                          ("no_safe_policy", NoSafePolicy), ("no_perception_policy", NoPerceptionPolicy),
                          ("replan_failure_policy", ReplanFailurePolicy)):
            if not isinstance(getattr(self, name), typ):
                raise ConfigError(f"FilterConfig.{name} must be a {typ.__name__}, got {getattr(self, name)!r}")
        if (self.max_step_heading_change_rad is not None
                and self.recovery.max_deviation_rad > self.max_step_heading_change_rad + 1e-12):
            raise ConfigError(
                "FilterConfig.recovery.max_deviation_rad exceeds max_step_heading_change_rad: such recovery arcs "
                "would always be vetoed; lower the recovery deviation or raise the step limit"
            )
        if self.start_tolerance_m > 0.01 or self.start_tolerance_rad > math.radians(1.0) + 1e-12:
            raise ConfigError("FilterConfig start tolerances must not exceed Trajectory.then's splice tolerance (1 cm, 1 deg)")


@dataclass(frozen=True)
class CandidateRecord:
    """One scored recovery candidate in a :class:`FilterDecision`."""

    direction: Direction
    deviation_rad: float
    features: StepFeatures
    score: float
    safe: bool
    chosen: bool
    alignment_cost: float
    near_unsafe: bool
    trajectory: Trajectory | None = None  # the recovery arc


class CandidateTable(collections.abc.Sequence):
    """The scored candidates of a decision: arrays, with :class:`CandidateRecord` views built on access."""

    __slots__ = ("features", "deviation_rad", "score", "safe", "chosen_index", "alignment_cost", "near_unsafe",
                 "trajectories", "_rows")

    def __init__(self, features: StepBatch, deviation_rad: np.ndarray, score: np.ndarray, safe: np.ndarray,
                 chosen_index: int | None, alignment_cost: np.ndarray, near_unsafe: np.ndarray,
                 trajectories: Sequence[Trajectory] = ()) -> None:
        for a in (deviation_rad, score, safe, alignment_cost, near_unsafe):
            a.setflags(write=False)
        self.features = features
        self.deviation_rad = deviation_rad
        self.score = score
        self.safe = safe
        self.chosen_index = chosen_index
        self.alignment_cost = alignment_cost
        self.near_unsafe = near_unsafe
        self.trajectories = tuple(trajectories) if trajectories else (None,) * len(score)
        self._rows: list[CandidateRecord | None] | None = None

    @property
    def direction(self) -> np.ndarray:
        return self.features.direction

    def __len__(self) -> int:
        return int(self.score.shape[0])

    def _row(self, i: int) -> CandidateRecord:
        f = self.features
        return CandidateRecord(Direction.FORWARD if f.direction[i] == 1 else Direction.BACKWARD,
                               float(self.deviation_rad[i]), f.record(i), float(self.score[i]), bool(self.safe[i]),
                               i == self.chosen_index, float(self.alignment_cost[i]), bool(self.near_unsafe[i]),
                               self.trajectories[i])

    def _all(self) -> list[CandidateRecord]:
        if self._rows is None or any(r is None for r in self._rows):
            rows = self._rows or [None] * len(self)
            self._rows = [r if r is not None else self._row(i) for i, r in enumerate(rows)]
        return self._rows  # type: ignore[return-value]

    def __getitem__(self, i):
        if isinstance(i, (int, np.integer)):  # one record: built alone (the chosen one is read often), then kept
            n = len(self)
            j = int(i) + n if i < 0 else int(i)
            if not 0 <= j < n:
                raise IndexError(f"candidate index {i} out of range ({n} candidates)")
            if self._rows is None:
                self._rows = [None] * n  # type: ignore[list-item]
            if self._rows[j] is None:
                self._rows[j] = self._row(j)  # type: ignore[call-overload]
            return self._rows[j]
        return self._all()[i]

    def __iter__(self):
        return iter(self._all())

    def __repr__(self) -> str:
        return f"CandidateTable(n={len(self)}, safe={int(self.safe.sum())}, chosen={self.chosen_index})"


@dataclass(frozen=True, eq=False)
class FilterDecision:
    """The record of one filter call (also the ``decision`` of a NoSafeActionError).

    ``step`` / ``step_score``: the inner plan's next step and its score (None
    when UNSCORED).  ``candidates``: every scored recovery candidate (a
    :class:`CandidateTable`: a sequence of :class:`CandidateRecord`, with the
    arrays behind it as attributes);
    ``rejected``: candidates dropped before scoring (collision, curvature).
    ``choice_rule``: "alignment", "aligned_margin" / "best_score" (the aligned choice was too
    close to an unsafe candidate and was discarded: :class:`NearUnsafeChoice`), "alignment_near_unsafe"
    (the discarded one was the only safe candidate), "best_effort" or "".  ``recovery``: the
    chosen arc, as scored (moved in time onto the timeline of the trajectory it
    is part of; where the robot runs it is ``Plan.commit``'s business).
    ``elapsed_s``: the filter's own time (features, scoring, recovery, splice);
    ``inner_elapsed_s``: time spent in the inner generator (plan and replan).
    ``superseded``: after a veto, the interventions recorded in the inner plan
    that was discarded (they describe a trajectory that is not executed, so
    they are kept here rather than in ``Plan.interventions``).
    ``checked``: the inner plan's trajectory the scored step was cut from (its first
    ``step.length_m`` of arc length is the step; a reference, nothing is copied), for
    loggers and plots; None when UNSCORED.
    """

    verdict: Verdict
    generator: str
    threshold: float
    step: StepFeatures | None = None
    step_score: float | None = None
    candidates: Sequence[CandidateRecord] = ()
    rejected: tuple[RejectedCandidate, ...] = ()
    chosen_index: int | None = None
    recovery: Trajectory | None = None
    choice_rule: str = ""
    reason: str = ""
    elapsed_s: float = 0.0
    inner_elapsed_s: float = 0.0
    superseded: tuple["FilterDecision", ...] = ()
    checked: Trajectory | None = None

    @property
    def score(self) -> float | None:
        """Alias of :attr:`step_score` (what loggers read)."""
        return self.step_score

    @property
    def chosen(self) -> CandidateRecord | None:
        return None if self.chosen_index is None else self.candidates[self.chosen_index]

    @property
    def vetoed(self) -> bool:
        return self.verdict in (Verdict.VETOED_RECOVERED, Verdict.VETOED_NO_SAFE)

    def summary(self) -> dict[str, Any]:
        """Plain Python values (JSON-ready, no trajectories) for run logs and result files."""
        def feat(f: StepFeatures | None) -> dict[str, Any] | None:
            if f is None:
                return None
            return {"direction": int(f.direction), "heading_change_deg": math.degrees(f.heading_change_rad),
                    "n3d": f.n3d, "length_m": f.length_m, "end_pose": [f.end_pose.x, f.end_pose.y, f.end_pose.yaw]}

        c = self.chosen
        return {
            "verdict": self.verdict.value, "generator": self.generator, "threshold": self.threshold,
            "step": feat(self.step), "step_score": self.step_score, "reason": self.reason,
            "n_candidates": len(self.candidates), "n_safe": int(sum(1 for x in self.candidates if x.safe)),
            "n_rejected": len(self.rejected), "choice_rule": self.choice_rule,
            "chosen": None if c is None else {"direction": int(c.direction), "deviation_deg": math.degrees(c.deviation_rad),
                                              "score": c.score, "safe": c.safe, "features": feat(c.features)},
            "recovery_length_m": None if self.recovery is None else self.recovery.length_m, "elapsed_s": self.elapsed_s, "inner_elapsed_s": self.inner_elapsed_s,
        }


class SlamSafetyFilter(GeneratorWrapper):
    """Vetoes unsafe next steps of ``inner``'s plans and splices in recovery arcs.

    ``inner``: any :class:`TrajectoryGenerator` (TypeError otherwise).
    ``scorer``: a :class:`StepScorer`.  ``validity``: optional extra check of
    recovery arcs ((P, 3) poses -> (P,) bool), on top of the request's grid.
    The wrapped generator is available as :attr:`inner` (no attribute forwarding).
    """

    def __init__(
        self,
        inner: TrajectoryGenerator,
        scorer: StepScorer,
        config: FilterConfig | None = None,
        hub: EventHub | None = None,
        *,
        validity: Validity | None = None,
    ) -> None:
        if not isinstance(scorer, StepScorer):
            raise TypeError(f"SlamSafetyFilter needs a StepScorer (an object with score(steps, perception)), got {type(scorer).__name__}")
        if config is not None and not isinstance(config, FilterConfig):
            raise TypeError(f"config must be a FilterConfig, got {type(config).__name__}")
        if validity is not None and not callable(validity):
            raise TypeError("validity must be a callable (P, 3) poses -> (P,) bool")
        cfg = config or FilterConfig()
        super().__init__(inner, hub=hub, start_tolerance_m=cfg.start_tolerance_m,
                         start_tolerance_rad=cfg.start_tolerance_rad)
        self.scorer = scorer
        self.config = cfg
        self.validity = validity

    def __call__(self, request: PlanningRequest) -> Plan:
        return self.plan(request)

    def carry_commitment(self, inner_plan: Plan, new_trajectory: Trajectory) -> Commitment | None:
        """The filter never changes an inner trajectory it passes on (SAFE / UNSCORED return it unchanged);
        after a veto the plan carries the filter's own commitment (the recovery arc), not the inner one."""
        if new_trajectory is inner_plan.trajectory:
            return inner_plan.commit
        raise CommitmentError("SlamSafetyFilter returns an inner trajectory only unchanged", generator=repr(self))

    # ------------------------------------------------------------------ calls
    def _score(self, steps: StepBatch, perception: PerceptionState | None) -> np.ndarray:
        try:
            raw = self.scorer.score(steps, perception)
        except Exception as e:  # noqa: BLE001 - a failing scorer is a typed error, never a silent pass
            raise ScorerError(f"scorer {self.scorer!r} raised {type(e).__name__}: {e}", generator=repr(self)) from e
        try:
            arr = np.array(raw, dtype=float)  # a copy: the decision freezes it, the scorer keeps its own
        except (TypeError, ValueError) as e:
            raise ScorerError(f"scorer {self.scorer!r} returned non-numeric scores ({type(raw).__name__})",
                              generator=repr(self)) from e
        if arr.shape != (len(steps),):
            raise ScorerError(f"scorer {self.scorer!r} returned shape {arr.shape} for {len(steps)} steps; "
                              f"it must return one score per step", generator=repr(self))
        if (math.isnan(arr[0]) if arr.shape == (1,) else np.isnan(arr).any()):
            raise ScorerError(f"scorer {self.scorer!r} returned NaN for step(s) {np.flatnonzero(np.isnan(arr)).tolist()}",
                              generator=repr(self))
        return arr

    def _features(self, steps: Sequence[Trajectory], perception: PerceptionState, prepared: PreparedPoints) -> StepBatch:
        return feature_table(steps, perception.points_world, perception.camera, self.config.n3d, self.config.heading_mode,
                             world_from_camera_now=perception.world_from_camera, prepared=prepared)

    def _safe(self, scores: np.ndarray, feats: StepBatch) -> np.ndarray:
        ok = scores >= self.config.threshold
        if self.config.max_step_heading_change_rad is not None:
            ok &= feats.heading_change_rad <= self.config.max_step_heading_change_rad + 1e-9
        return ok

    def _record(self, plan_in: Plan, trajectory: Trajectory, decision: FilterDecision, me: str) -> Plan:
        if self.hub is not None:
            emit(self.hub, EVENT_DECISION, float(trajectory.t_s[0]), decision=decision, generator=me)
        return self.wrap_plan(plan_in, trajectory, interventions=plan_in.interventions + (decision,), generator=me)

    # ------------------------------------------------------------------- plan
    def plan(self, request: PlanningRequest) -> Plan:
        if not isinstance(request, PlanningRequest):
            raise InvalidInputError(f"plan() needs a PlanningRequest, got {type(request).__name__}")
        t_begin = time.perf_counter()
        clock = [0.0]  # inner generator time

        def own() -> float:
            return time.perf_counter() - t_begin - clock[0]

        cfg = self.config
        inner_plan = self.call_inner(request, clock=clock)
        traj = inner_plan.trajectory
        perception = request.perception
        me = repr(self)
        lim = cfg.max_alignment_residual_m
        if (perception is None or perception.tracking is TrackingState.NOT_INITIALIZED
                or (lim is not None and perception.alignment_residual_m > lim)):
            why = ("no perception state" if perception is None else "SLAM not initialised"
                   if perception.tracking is TrackingState.NOT_INITIALIZED else
                   f"SLAM-to-world alignment residual {perception.alignment_residual_m:.3f} m > {lim} m")
            if cfg.no_perception_policy is NoPerceptionPolicy.RAISE:
                raise ScorerError(f"cannot score the next step: {why}; pass request.perception or set "
                                  "FilterConfig.no_perception_policy=PASS_THROUGH", generator=me)
            d = FilterDecision(Verdict.UNSCORED, me, cfg.threshold, reason=why, elapsed_s=own(), inner_elapsed_s=clock[0])
            return self._record(inner_plan, traj, d, me)

        prepared = prepared_points(perception)
        cut = cut_step(traj, cfg.step_length_m)  # the next step and its features in one scan
        ft = cut.batch(perception.points_world, perception.camera, cfg.n3d, cfg.heading_mode,
                       world_from_camera_now=perception.world_from_camera, prepared=prepared)
        score = float(self._score(ft, perception)[0])
        feat = ft.record(0)
        lim_rad = cfg.max_step_heading_change_rad
        safe = score >= cfg.threshold and (lim_rad is None or feat.heading_change_rad <= lim_rad + 1e-9)  # as _safe
        if safe:
            d = FilterDecision(Verdict.SAFE, me, cfg.threshold, feat, score, elapsed_s=own(), inner_elapsed_s=clock[0],
                               checked=traj)
            return self._record(inner_plan, traj, d, me)

        reason = (f"step score {score:.3g} < threshold {cfg.threshold:.3g}" if score < cfg.threshold else
                  f"step heading change {math.degrees(feat.heading_change_rad):.1f} deg > "
                  f"{math.degrees(cfg.max_step_heading_change_rad or 0.0):.1f} deg")
        m = cfg.max_vetoes_at_pose
        if m is not None and request.vetoes_here >= m:  # a limit cycle (the caller's count): let the step through
            d = FilterDecision(Verdict.PASSED_STUCK, me, cfg.threshold, feat, score,
                               reason=f"{reason}; {request.vetoes_here} earlier cycles from here were vetoed "
                                      f"(request.vetoes_here >= max_vetoes_at_pose {m}): let through",
                               elapsed_s=own(), inner_elapsed_s=clock[0], checked=traj)
            return self._record(inner_plan, traj, d, me)

        # ---- vetoed: score the recovery arcs in one batch
        rs = recovery_set(request.start, cfg.recovery, t0_s=float(traj.t_s[0]), validity=self.validity,
                          grid=request.world if cfg.check_recovery_collisions else None)
        cands = rs.candidates
        m = len(cands)
        trajs = [c.trajectory for c in cands]
        cft = self._features(trajs, perception, prepared)
        if m:
            cscores = self._score(cft, perception)
        else:
            cscores = np.zeros(0)
        csafe = self._safe(cscores, cft)
        devs = np.fromiter((c.deviation_rad for c in cands), dtype=float, count=m)
        cost = self._alignment_cost(traj, cft.end_poses) if m else np.zeros(0)
        near = self._near_unsafe(devs, cft.direction, csafe)
        chosen, rule = self._choose(cscores, csafe, cost, near, cfg.near_unsafe_choice)
        if chosen is None and m and cfg.no_safe_policy is NoSafePolicy.BEST_EFFORT:
            best = np.flatnonzero(cscores == cscores.max())
            chosen, rule = int(best[np.argmin(cost[best])]), "best_effort"
        records = CandidateTable(cft, devs, cscores, csafe, chosen, cost, near, trajs)
        if chosen is None:
            d = FilterDecision(Verdict.VETOED_NO_SAFE, me, cfg.threshold, feat, score, records, rs.rejected,
                               reason=reason + ("; no recovery candidate is safe" if m else
                                                f"; all {len(rs.rejected)} recovery candidates were rejected (collision/limits)"),
                               elapsed_s=own(), inner_elapsed_s=clock[0], checked=traj)
            emit(self.hub, EVENT_DECISION, float(traj.t_s[0]), decision=d, generator=me)
            raise NoSafeActionError(f"next step vetoed ({d.reason}); the robot should stop", generator=me, decision=d)

        rec: RecoveryCandidate = cands[chosen]
        replan_request = dataclasses.replace(  # another pose (no veto history there); route around this veto
            request, start=rec.trajectory.end, start_direction=rec.direction, vetoes_here=0,
            avoid_xy=request.avoid_xy + ((float(feat.end_pose.x), float(feat.end_pose.y)),))
        replan_error = None
        try:
            replan = self.call_inner(replan_request, clock=clock)
        except PlanningError as e:
            emit(self.hub, EVENT_REPLAN_FAILED, float(traj.t_s[0]), error=e, recovery=rec.trajectory, generator=me)
            if cfg.replan_failure_policy is ReplanFailurePolicy.RAISE:
                raise
            replan, replan_error = None, e
        verdict = Verdict.VETOED_RECOVERED if csafe[chosen] else Verdict.VETOED_NO_SAFE
        why = reason + ("" if csafe[chosen] else "; no safe candidate, best effort") + (
            "" if replan_error is None else f"; no plan from the recovery's end ({type(replan_error).__name__}): "
                                            "the recovery arc alone")
        d = FilterDecision(verdict, me, cfg.threshold, feat, score, records, rs.rejected, chosen, rec.trajectory,
                           rule, why, own(), clock[0], inner_plan.interventions, checked=traj)
        if replan is None:  # ARC_ONLY: the robot executes the recovery, then the next request plans from there
            commit = Commitment(len(rec.trajectory) - 1, float(rec.trajectory.arc_length_m()[-1]), me,
                                "recovery arc (no plan from its end)")
            out = Plan(rec.trajectory, me, (d,), commit, {"replan_error": str(replan_error)})
            emit(self.hub, EVENT_DECISION, float(rec.trajectory.t_s[0]), decision=d, generator=me)
            emit(self.hub, Kinds.PLAN, float(rec.trajectory.t_s[0]), generator=me, trajectory=rec.trajectory)
            return out
        spliced = rec.trajectory.then(replan.trajectory)
        shift = float(rec.trajectory.t_s[-1] - replan.trajectory.t_s[0])
        # the robot executes the recovery arc (what this filter scored), then plans again; the replanned
        # part's own commitment (an inner filter's arc after the recovery) is superseded by this one
        commit = Commitment(len(rec.trajectory) - 1, float(spliced.arc_length_m()[len(rec.trajectory) - 1]), me,
                            "recovery arc" if csafe[chosen] else "recovery arc (best effort)")
        out = Plan(spliced, me, tuple(_shifted(x, shift) for x in replan.interventions) + (d,), commit,
                   dict(replan.info))
        emit(self.hub, EVENT_DECISION, float(spliced.t_s[0]), decision=d, generator=me)
        emit(self.hub, Kinds.PLAN, float(spliced.t_s[0]), generator=me, trajectory=spliced)
        return out

    # ------------------------------------------------------------ choice rule
    def _alignment_cost(self, path: Trajectory, ends: np.ndarray) -> np.ndarray:
        cfg = self.config
        s = path.arc_length_m()
        horizon = 2.0 * cfg.alignment_lookahead_m + cfg.recovery.length_m
        n = int(np.searchsorted(s, horizon, side="right"))
        n = min(max(n + 1, 2), len(path))
        P = path.poses[:n, :2]
        # reference heading: the path's yaw at the lookahead arc length (its end if shorter)
        la = min(cfg.alignment_lookahead_m, float(s[-1]))
        i = int(np.clip(np.searchsorted(s, la, side="right") - 1, 0, len(path) - 2))
        ds = s[i + 1] - s[i]
        a = 0.0 if ds <= 0 else (la - s[i]) / ds
        y0, y1 = path.poses[i, 2], path.poses[i + 1, 2]
        yaw_ref = y0 + min(a, 1.0) * float(wrap_angle(y1 - y0))
        # distance from each end to the polyline P (point-to-segment), component-wise on (M, S) arrays
        ax, ay = P[:-1, 0][None, :], P[:-1, 1][None, :]
        bx, by = P[1:, 0][None, :] - ax, P[1:, 1][None, :] - ay
        L2 = bx * bx + by * by
        ex, ey = ends[:, 0:1] - ax, ends[:, 1:2] - ay
        tt = np.clip((ex * bx + ey * by) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
        dx, dy = ex - tt * bx, ey - tt * by
        dist = np.sqrt((dx * dx + dy * dy).min(axis=1))
        dyaw = np.abs(wrap_angle(ends[:, 2] - yaw_ref))
        return dist + cfg.alignment_heading_weight_m_per_rad * dyaw

    def _near_unsafe(self, dev: np.ndarray, dr: np.ndarray, safe: np.ndarray) -> np.ndarray:
        same = dr[:, None] == dr[None, :]
        close = np.abs(dev[:, None] - dev[None, :]) <= self.config.unsafe_margin_rad + 1e-9
        return (same & close & ~safe[None, :]).any(axis=1)

    @staticmethod
    def _choose(scores: np.ndarray, safe: np.ndarray, cost: np.ndarray, near: np.ndarray,
                near_choice: NearUnsafeChoice = NearUnsafeChoice.BEST_SCORE) -> tuple[int | None, str]:
        """The choice among the scored recovery candidates: (index or None, rule).

        1. Among the safe candidates, the best aligned one (least ``cost``): rule "alignment".
        2. If it is too close to an unsafe candidate (``near``) it is discarded -- never re-picked -- and
           * ``NearUnsafeChoice.ALIGNED_MARGIN``: the best-aligned safe candidate that is not too close to an
             unsafe one is chosen: rule "aligned_margin"; if every safe candidate is too close, as BEST_SCORE;
           * ``NearUnsafeChoice.BEST_SCORE`` (the paper's words): the safe candidate with the best score among the
             *others* is chosen (ties: the better aligned): rule "best_score".
        3. If the discarded one was the only safe candidate, it is kept after all (a safe arc
           next to an unsafe one beats stopping): rule "alignment_near_unsafe".
        None when no candidate is safe.
        """
        idx = np.flatnonzero(safe)
        if idx.size == 0:
            return None, ""
        aligned = int(idx[np.argmin(cost[idx])])
        if not near[aligned]:
            return aligned, "alignment"
        others = idx[idx != aligned]
        if others.size == 0:
            return aligned, "alignment_near_unsafe"
        if near_choice is NearUnsafeChoice.ALIGNED_MARGIN:
            clear = others[~near[others]]
            if clear.size:
                return int(clear[np.argmin(cost[clear])]), "aligned_margin"
        best = others[scores[others] == scores[others].max()]
        return int(best[np.argmin(cost[best])]), "best_score"


def _shifted(decision: FilterDecision, dt_s: float) -> FilterDecision:
    """A FilterDecision of the replanned part, moved onto the spliced trajectory's timeline.

    The recovery arc moves; the candidate arcs keep their original times
    (they are alternatives, not part of the output).
    """
    if dt_s == 0.0 or decision.recovery is None:
        return decision
    return dataclasses.replace(decision, recovery=decision.recovery.shifted(dt_s))


# ------------------------------------------------------------ function adapter
class FunctionGenerator:
    """Adapts a plain function ``f(request) -> Trajectory | Plan`` to a TrajectoryGenerator."""

    def __init__(self, function: Callable[[PlanningRequest], Any], name: str | None = None) -> None:
        if not callable(function):
            raise TypeError(f"FunctionGenerator needs a callable, got {type(function).__name__}")
        self.function = function
        self.name = name or getattr(function, "__name__", type(function).__name__)

    def plan(self, request: PlanningRequest) -> Plan:
        out = self.function(request)
        if isinstance(out, Plan):
            return out
        if isinstance(out, Trajectory):
            return Plan(out, repr(self))
        raise InnerGeneratorError(f"{self.name} returned {type(out).__name__}; it must return a Trajectory or a Plan "
                                  "(or raise a PlanningError)", generator=repr(self))

    def __repr__(self) -> str:
        return f"FunctionGenerator({self.name})"


def slam_safety_filter(
    scorer: StepScorer,
    config: FilterConfig | None = None,
    *,
    hub: EventHub | None = None,
    name: str | None = None,
    validity: Validity | None = None,
) -> Callable[[Callable[[PlanningRequest], Any]], SlamSafetyFilter]:
    """Decorator: ``@slam_safety_filter(scorer, config)`` over ``def f(request) -> Trajectory``
    gives a :class:`SlamSafetyFilter` over ``FunctionGenerator(f)``; call it
    like the function (``f(request)``) or use ``f.plan(request)``.  It returns a Plan.
    """
    def wrap(function: Callable[[PlanningRequest], Any]) -> SlamSafetyFilter:
        return SlamSafetyFilter(FunctionGenerator(function, name), scorer, config, hub, validity=validity)

    return wrap


__all__ = [
    "EVENT_DECISION", "EVENT_REPLAN_FAILED", "NearUnsafeChoice", "ReplanFailurePolicy", "CandidateRecord", "CandidateTable", "FilterConfig", "FilterDecision", "FunctionGenerator",
    "NoPerceptionPolicy", "NoSafePolicy", "SlamSafetyFilter", "Verdict", "slam_safety_filter",
]
