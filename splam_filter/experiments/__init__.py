"""The navigation experiments behind ``splam-filter eval`` and ``splam-filter report``.

* :mod:`~splam_filter.experiments.spec`: :class:`RunSpec`, one run, validated on construction;
* :mod:`~splam_filter.experiments.run`: :func:`run_one` (world, robot, SLAM, generator stack, navigator ->
  :class:`RunRecord`);
* :mod:`~splam_filter.experiments.store`: the results folder (``config.json``, ``runs.jsonl``; resume,
  refusal of another configuration);
* :mod:`~splam_filter.experiments.runner`: runs in parallel worker processes (or on Ray,
  :mod:`~splam_filter.experiments.ray_backend`), crashes recorded as errors;
* :mod:`~splam_filter.experiments.named`: ``table1`` / ``table2`` / ``steps`` / ``quick`` and flag overrides;
* :mod:`~splam_filter.experiments.report`: the markdown report.

Outcomes (``RunRecord.outcome``): ``reached``, ``slam_failed`` (the first failure verdict of the step rule:
lost, re-initialised, or a large pose error accrued within one step -- :mod:`splam_filter.slam.failure`),
``slam_not_initialized`` (the initialisation manoeuvre never initialised SLAM), ``collision``,
``planning_failed`` (including the filter's "no safe action"), ``time_limit`` (simulated time), ``error``
(the run raised or its worker process died; the message is kept).

Success (``RunRecord.success``) per variant:

* ``plain`` (the paper's setting): the robot localises with SLAM (``NavigatorConfig(localization="slam")``)
  and the run stops at the first SLAM failure.  Success = the goal reached within the task's tolerance by
  ground truth, no collision, within the time limit, and no SLAM failure under the step rule.  Slow drift is
  not a failure: it shows as ATE and final error beside the count.
* ``odom``: the robot localises with SLAM fused with wheel odometry
  (:class:`~splam_filter.slam.fusion.OdometryEkf`: an EKF predicting with odometry increments and updating
  with SLAM's pose, SLAM poses rejected by an innovation gate and by an odometry-consistency check of SLAM's
  scale over the last half metre; until 2026-12-17 the complementary switch
  :class:`~splam_filter.slam.fusion.OdometryBridge`) and keeps going through SLAM failures; a vetoed step
  with no safe recovery does not stop it either (``NoSafePolicy.BEST_EFFORT``: the highest-scoring candidate
  runs; until 2026-12-17 such runs ended PLANNING_FAILED, as plain runs still do)
  (``stop_on_slam_failure=False``); the filter scores with SLAM's map points whenever SLAM has them.
  Success = the goal reached within tolerance by ground truth, no collision, within the time limit (a SLAM
  failure on the way is recorded in ``failure_reason``, not counted against it).
* ``reloc-odom``: as ``odom``, and after SLAM loses tracking the robot drives back to face the most recent
  well-tracked pose so SLAM can relocalise, at most 2 attempts per run, as in the paper
  (:class:`~splam_filter.planners.relocalise.RelocalisationShim` outermost; ``RunRecord.relocalisations``).
  Success as for ``odom``.

Every run scored by ``q`` without ``--table`` uses the shipped, learned table
(:mod:`splam_filter.core.shipped`) and says so in its record and the report (``--table prior``: the reward
prior, and the record says ``table: reward prior``).
"""

from splam_filter.experiments.named import ExperimentConfig, ExperimentPlan, Group, compose, named_experiment, plan_experiment
from splam_filter.experiments.run import RunRecord, run_one
from splam_filter.experiments.runner import run_experiment, run_specs
from splam_filter.experiments.spec import OUTCOMES, PLANNERS, SCORERS, VARIANTS, RunSpec
from splam_filter.experiments.store import ResultsStore, read_runs

__all__ = ["ExperimentConfig", "ExperimentPlan", "Group", "OUTCOMES", "PLANNERS", "ResultsStore", "RunRecord", "RunSpec",
           "SCORERS", "VARIANTS", "compose", "named_experiment", "plan_experiment", "read_runs", "run_experiment",
           "run_one", "run_specs"]
