"""The scan matcher on hand-made grids and scans (exact geometry, no simulator)."""

import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.types import OccupancyGrid, Pose2D
from splam_filter.planners.scan_match import (
    ScanMatchConfig,
    ScanMatcher,
    ScanMatchStatus,
    signed_distance_field,
)

RES = 0.05


def room(w_m=6.0, h_m=4.0, box=True):
    """A walled room, 0.1 m walls, with an off-centre box so no symmetry fools the match."""
    h, w = int(round(h_m / RES)), int(round(w_m / RES))
    occ = np.zeros((h, w), bool)
    occ[:2, :] = occ[-2:, :] = True
    occ[:, :2] = occ[:, -2:] = True
    if box:
        occ[int(2.5 / RES):int(3.0 / RES), int(4.0 / RES):int(4.8 / RES)] = True
    return OccupancyGrid(occ, RES)


def cast(grid, pose, n=360, max_range=8.0):
    """Exact rays through the grid from ``pose`` (a 5 mm march): base-frame angles and ranges, inf for no hit."""
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    r = np.full(n, np.inf)
    for i, ai in enumerate(a):
        d = np.arange(0.01, max_range, 0.005)
        xy = np.column_stack([pose.x + d * math.cos(pose.yaw + ai), pose.y + d * math.sin(pose.yaw + ai)])
        hit = np.flatnonzero(grid.is_occupied(xy))
        if hit.size:
            r[i] = d[hit[0]]
    return a, r


def test_the_signed_distance_field_is_zero_on_the_boundary_positive_outside_negative_inside():
    g = room()
    sdf = signed_distance_field(g)
    assert sdf[40, 60] > 1.0  # the room's middle, about 2 m from every wall... less the box
    assert sdf[0, 0] < 0 and sdf[2, 60] == pytest.approx(0.5 * RES)  # the first free cell, half a cell off
    assert sdf[1, 60] == pytest.approx(-0.5 * RES)
    with pytest.raises(InvalidInputError, match="no occupied cell"):
        signed_distance_field(OccupancyGrid(np.zeros((4, 4), bool), RES))


@pytest.mark.parametrize("offset", [(0.3, -0.2, 4.0), (-0.4, 0.25, -6.0), (0.0, 0.0, 0.0)])
def test_a_belief_off_by_decimetres_is_matched_back_to_the_truth(offset):
    g = room()
    truth = Pose2D(2.2, 1.6, math.radians(30))
    a, r = cast(g, truth)
    belief = Pose2D(truth.x + offset[0], truth.y + offset[1], truth.yaw + math.radians(offset[2]))
    res = ScanMatcher(g).match(belief, a, r)
    assert res.status is ScanMatchStatus.ACCEPTED and res.accepted
    assert math.hypot(res.pose.x - truth.x, res.pose.y - truth.y) < 0.03
    assert abs(math.degrees(res.pose.yaw - truth.yaw)) < 0.5
    assert res.correction_m == pytest.approx(math.hypot(offset[0], offset[1]), abs=0.04)
    assert res.n_hits == 360 and res.inlier_fraction > 0.95


def test_a_corridor_leaves_its_axis_at_the_belief():
    """Two long parallel walls and nothing else in range: across the corridor and the heading are matched, along it
    the scan says nothing and the prior keeps the belief's coordinate (no wandering)."""
    h, w = int(2.0 / RES), int(40.0 / RES)
    occ = np.zeros((h, w), bool)
    occ[:2, :] = occ[-2:, :] = True
    g = OccupancyGrid(occ, RES)
    truth = Pose2D(20.0, 1.0, 0.0)
    a, r = cast(g, truth, max_range=5.0)
    belief = Pose2D(20.3, 1.15, math.radians(3))
    res = ScanMatcher(g).match(belief, a, r)
    assert res.accepted
    assert abs(res.pose.y - truth.y) < 0.03 and abs(math.degrees(res.pose.yaw)) < 0.5
    assert res.pose.x == pytest.approx(belief.x, abs=0.05)


def test_untrusted_matches_keep_the_belief_and_say_why():
    g = room()
    truth = Pose2D(2.2, 1.6, 0.0)
    a, r = cast(g, truth)
    m = ScanMatcher(g)
    few = np.full_like(r, np.inf)
    few[:10] = r[:10]
    res = m.match(truth, a, few)
    assert res.status is ScanMatchStatus.TOO_FEW_HITS and res.pose == truth and res.n_hits == 10
    # a scan of another place (the map does not explain it) from the same belief
    other = room(w_m=3.0, h_m=3.0, box=False)
    a2, r2 = cast(other, Pose2D(1.0, 1.0, 0.0))
    res = m.match(truth, a2, r2)
    assert res.status in (ScanMatchStatus.POOR_FIT, ScanMatchStatus.TOO_LARGE) and res.pose == truth
    # a belief 0.5 m off, beyond a 0.2 m max_correction_m: refused rather than trusted
    tight = ScanMatcher(g, ScanMatchConfig(max_correction_m=0.2))
    res = tight.match(Pose2D(2.6, 1.9, 0.0), a, r)
    assert res.status is ScanMatchStatus.TOO_LARGE and res.pose == Pose2D(2.6, 1.9, 0.0)


def test_bad_input_and_config_get_clear_errors():
    g = room()
    m = ScanMatcher(g)
    with pytest.raises(InvalidInputError, match="one range per ray"):
        m.match(Pose2D(1, 1, 0), np.zeros(3), np.zeros(4))
    with pytest.raises(InvalidInputError, match="Pose2D"):
        m.match((1, 1, 0), np.zeros(3), np.zeros(3))
    with pytest.raises(InvalidInputError, match="OccupancyGrid"):
        ScanMatcher(np.zeros((3, 3)))
    for bad in (dict(iterations=0), dict(min_hits=2), dict(huber_m=-1.0), dict(min_inlier_fraction=1.5),
                dict(prior_sigma_deg=float("nan"))):
        with pytest.raises(ConfigError, match="ScanMatchConfig"):
            ScanMatchConfig(**bad)
    # NaN ranges are rays without a hit, not an error
    a, r = cast(g, Pose2D(2.2, 1.6, 0.0))
    r[::2] = np.nan
    assert m.match(Pose2D(2.25, 1.6, 0.0), a, r).accepted
