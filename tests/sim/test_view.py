"""faced_surfaces: what the horizontal field of view at a floor pose falls on, from the map file."""

import math

import pytest

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.types import Pose2D
from splam_filter.sim.mapspec import Box, MapSpec, Texture, Wall
from splam_filter.sim.view import faced_surfaces


def _spec():
    plain, rich = Texture("plain"), Texture("rich", seed=1)
    walls = (Wall(4.0, -2.0, 4.0, 2.0, 0.2, 2.5, plain),)  # a plain wall 3.9 m ahead (its face), 4 m long
    boxes = (Box(0.0, 3.0, 3.0, 1.0, 1.0, 0.0, rich),)  # a textured box to the left, 3 m wide
    return MapSpec("t", 10.0, 10.0, walls, boxes, (), (), Texture("sparse"))


def test_a_plain_wall_filling_the_view():
    v = faced_surfaces(_spec(), Pose2D(0.0, 0.0, 0.0), math.radians(40.0), n_rays=21)
    assert v.fractions == {"plain": 1.0} and v.plain_fraction == 1.0
    assert v.median_distance_m == pytest.approx(3.9 / math.cos(math.radians(10.0)), abs=1e-9)  # along the median ray
    one = faced_surfaces(_spec(), Pose2D(0.0, 0.0, 0.0), math.radians(40.0), n_rays=1)
    assert one.median_distance_m == pytest.approx(3.9, abs=1e-9)  # the wall's face, half its thickness in front


def test_the_view_splits_between_surfaces_and_open_space():
    v = faced_surfaces(_spec(), Pose2D(0.0, 0.0, math.pi / 2), math.radians(40.0), n_rays=21)  # facing the box
    assert v.fractions == {"rich": 1.0} and v.median_distance_m == pytest.approx(2.5 / math.cos(math.radians(10.0)))
    v = faced_surfaces(_spec(), Pose2D(0.0, 0.0, math.pi), math.radians(40.0), n_rays=21)  # nothing behind
    assert v.fractions == {"none": 1.0} and v.median_distance_m is None
    v = faced_surfaces(_spec(), Pose2D(0.0, 0.0, math.radians(45.0)), math.radians(90.0), n_rays=41)
    assert 0 < v.fractions["plain"] < 1 and 0 < v.fractions["rich"] < 1  # half towards each
    assert sum(v.fractions.values()) == pytest.approx(1.0)
    d = v.to_dict()
    assert set(d) == set(v.fractions) | {"median_distance_m"}


def test_bad_input_is_refused():
    with pytest.raises(InvalidInputError):
        faced_surfaces(_spec(), (0, 0, 0), 1.0)
    with pytest.raises(InvalidInputError, match="hfov"):
        faced_surfaces(_spec(), Pose2D(0, 0, 0), 4.0)
