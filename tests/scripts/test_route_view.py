"""scripts/route_view.py: the route's view profile from the map file (real grid path and ray casts, no SLAM)."""

import math


def test_map1_route_ends_facing_its_plain_west_wall(load_script):
    """map1's goal (1.5, 6) lies in front of the plain west wall of the north room: the route's last metres, driven
    west, look at it; the run east along the south strip (past the divider's start) does not."""
    r = load_script("route_view").route_profile("map1", step_m=0.5)
    s = r["samples"]
    assert r["path_length_m"] > 10 and len(s) == math.ceil(r["path_length_m"] / 0.5)
    assert all(0.0 <= x["plain"] <= 1.0 for x in s)
    last = [x for x in s if x["s_m"] >= r["path_length_m"] - 1.5]
    assert last and all(x["plain"] >= 0.8 and abs(abs(x["yaw_deg"]) - 180) < 30 for x in last)
    east = [x for x in s if 2.5 <= x["s_m"] <= 5.0]
    assert east and all(abs(x["yaw_deg"]) < 10 and x["plain"] < 0.5 for x in east)
    h = r["plain_at_least_half"]
    assert 0 < h["fraction_of_path"] < 1 and h["longest_m"] >= 2.0


def test_map1_driven_backwards_looks_at_texture_nearly_all_the_way(load_script):
    """The same map1 route with the camera looking back along it: the plain west wall and divider are behind, so
    plain surfaces fill half the view on a small share of it (the case for SlamAwareDirection)."""
    r = load_script("route_view").route_profile("map1", step_m=0.5)
    assert all(0.0 <= x["plain_backward"] <= 1.0 for x in r["samples"])
    fwd, back = r["plain_at_least_half"]["fraction_of_path"], r["backward"]["plain_at_least_half"]["fraction_of_path"]
    assert back < 0.1 < 0.4 < fwd
    best = r["better_direction"]
    assert best["plain_at_least_half"]["fraction_of_path"] <= back and best["switches"] >= 1
