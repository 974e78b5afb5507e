"""The generator contract over every real planner, and over SlamSafetyFilter stacks on top of them.

Planners are picked up when their module exists (they are written in parallel);
a missing module skips its cases with the reason.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from splam_filter.core.filter import FilterConfig, SlamSafetyFilter, Verdict
from splam_filter.core.qtable import QTable
from splam_filter.core.scorers import N3DScorer, QTableScorer
from splam_filter.core.types import Goal, OccupancyGrid, PlanningRequest, Pose2D
from splam_filter.testing import ContractLimits, check_generator
from splam_filter.testing.fakes import fake_wall_perception

pytestmark = pytest.mark.slow


def _module(name: str):
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as e:
        pytest.skip(f"{name} not available yet: {e}")


def room() -> OccupancyGrid:
    """8 m x 6 m room with walls on the border and a 0.6 m box at (4, 4.5)."""
    occ = np.zeros((60, 80), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[42:48, 37:43] = True
    return OccupancyGrid(occ, 0.1)


def requests():
    g = room()
    per = fake_wall_perception(Pose2D(2.0, 3.0, 0.0), wall_distance_m=3.5, half_width_m=2.5)
    return [
        # straight on towards the wall of points: usually safe
        PlanningRequest(Pose2D(2.0, 3.0, 0.0), Goal(5.5, 3.0), world=g, perception=per, seed=1),
        # the goal is behind and to the left: the plan turns away from the points -> vetoes and recovery
        PlanningRequest(Pose2D(2.0, 3.0, 0.0), Goal(1.5, 5.0), world=g, perception=per, seed=2),
    ]


def rrt():
    m = _module("splam_filter.planners.informed_rrt")
    return m.InformedRRTPlanner(m.InformedRRTConfig(max_iterations=300, turning_radius_m=0.4))


def bernstein():
    m = _module("splam_filter.bernstein")
    return m.BernsteinPlanner(m.BernsteinConfig(warm_start=False))


def nav_stack():
    ns = _module("splam_filter.planners.nav_stack")
    teb = _module("splam_filter.teb")
    return ns.NavStack(rrt(), teb.TebOptimizer(teb.TebConfig(n_poses=20, min_obstacle_dist_m=0.3)),
                       ns.NavStackConfig(horizon_m=2.0, warm_start=False))


def ruckig_over(inner_factory):
    def make():
        m = _module("splam_filter.planners.ruckig_param")
        return m.RuckigTimeParametrizer(inner_factory())

    return make


def global_bernstein():
    m = _module("splam_filter.planners.global_bernstein")
    return m.GlobalBernstein(bernstein())


PLANNERS = {
    "informed_rrt": rrt,
    "bernstein": bernstein,
    "nav_stack": nav_stack,
    "ruckig_bernstein": ruckig_over(bernstein),
    "ruckig_rrt": ruckig_over(rrt),
    "ruckig_global_bernstein": ruckig_over(global_bernstein),
}
# kinematic limits checked where the stack guarantees them (ruckig's defaults; recovery arcs run at 0.3 m/s)
LIMITS = {"ruckig_bernstein": ContractLimits(0.3, None), "ruckig_rrt": ContractLimits(0.3, None),
          "ruckig_global_bernstein": ContractLimits(0.3, None)}  # yaw rate: uncapped by default


def q_filter(inner):
    return SlamSafetyFilter(inner, QTableScorer(QTable.from_reward_prior()))


def stacked(inner):
    return SlamSafetyFilter(q_filter(inner), N3DScorer(), FilterConfig(threshold=50.0))


@pytest.mark.parametrize("name", sorted(PLANNERS))
@pytest.mark.parametrize("wrap", ["bare", "filter", "filter_over_filter"])
def test_planner_and_filter_stacks_pass_the_contract(name, wrap):
    gen = PLANNERS[name]()
    if wrap == "filter":
        gen = q_filter(gen)
    elif wrap == "filter_over_filter":
        gen = stacked(gen)
    rep = check_generator(gen, requests(), limits=LIMITS.get(name))
    assert rep.ok, "\n".join(rep.failures)
    if wrap != "bare":
        verdicts = {d.verdict for p in rep.plans for d in p.interventions}
        # both paths were exercised: a safe pass-through and a veto with a spliced recovery arc
        assert {Verdict.SAFE, Verdict.VETOED_RECOVERED} <= verdicts, verdicts
        assert repr(gen).startswith("SlamSafetyFilter<")


def test_repr_shows_the_stack():
    gen = q_filter(ruckig_over(bernstein)())
    assert repr(gen) == f"SlamSafetyFilter<Ruckig<{bernstein()!r}>>"
