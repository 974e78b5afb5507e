"""Map files: built-in maps, every validation error, texture seeds, description and pictures."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from splam_filter.core.errors import MapFileError
from splam_filter.sim.grid import nearest_obstacle
from splam_filter.sim.maps import (
    BOX_SURFACE_BASE,
    WALL_SURFACE_BASE,
    builtin_map_path,
    describe_map,
    get_task,
    list_maps,
    load_map,
    texture_seed,
    validate_map,
)

BUILTIN = ["training", "map1", "map2", "map3", "map5", "map6", "map7"]

GOOD = """\
[map]
name = "tiny"
size = [6.0, 4.0]
seed = 3

[[walls]]
segment = [0.0, 0.0, 6.0, 0.0]
[[walls]]
segment = [6.0, 0.0, 6.0, 4.0]
texture = "plain"
[[walls]]
segment = [6.0, 4.0, 0.0, 4.0]
texture = "sparse"
[[walls]]
segment = [0.0, 4.0, 0.0, 0.0]

[[boxes]]
center = [3.0, 2.0]
size = [0.6, 0.6]
yaw_deg = 30.0

[tasks.default]
start = [1.0, 1.0, 0.0]
goal = [5.0, 3.0]
"""


def write(tmp_path: Path, text: str, name: str = "m.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def bad(tmp_path: Path, text: str, field: str) -> MapFileError:
    """Load ``text`` as a map file; assert a MapFileError naming the file and ``field``."""
    p = write(tmp_path, text)
    with pytest.raises(MapFileError) as ei:
        load_map(p)
    e = ei.value
    assert e.file == str(p) and str(p) in str(e)
    assert e.field == field and f"'{field}'" in str(e), str(e)
    assert e.fix and "Fix:" in str(e)
    return e


# ------------------------------------------------------------- built-ins
def test_list_maps_names_every_built_in_map():
    assert sorted(list_maps()) == sorted(BUILTIN)
    for n in BUILTIN:
        assert builtin_map_path(n).is_file()


@pytest.mark.parametrize("name", BUILTIN)
def test_built_in_maps_parse_and_follow_the_design_rules(name):
    spec = load_map(name)
    assert spec.name == name and spec.source == str(builtin_map_path(name))
    assert spec == validate_map(builtin_map_path(name))
    assert any(t.name == "default" for t in spec.tasks)
    assert spec.lights and len(spec.walls) >= 4
    for w in spec.walls:
        assert 0.1 <= w.thickness_m <= 0.2 and w.height_m == pytest.approx(2.5)
    kinds = {w.texture.kind for w in spec.walls}
    assert {"rich", "sparse", "plain"} <= kinds
    if name == "training":
        assert (spec.size_x_m, spec.size_y_m) == (7.0, 10.0)
    elif name in ("map1", "map2", "map3"):
        assert 8.0 <= max(spec.size_x_m, spec.size_y_m) <= 14.0 and min(spec.size_x_m, spec.size_y_m) >= 7.0
    else:
        assert (spec.size_x_m, spec.size_y_m) == (20.0, 20.0)
        assert len(spec.tasks) >= 3
        assert max(w.length_m for w in spec.walls if w.texture.kind == "plain") >= 8.0  # long featureless walls


def test_training_map_has_one_plain_and_one_sparse_wall_and_the_named_tasks():
    spec = load_map("training")
    kinds = [w.texture.kind for w in spec.walls]
    assert kinds.count("plain") == 1 and kinds.count("sparse") == 1
    assert sum(w.length_m for w in spec.walls if w.texture.kind == "rich") > 0.6 * sum(w.length_m for w in spec.walls)
    names = {t.name for t in spec.tasks}
    assert {"reference", "plain_wall_turn"} <= names and len(names) >= 4
    assert 2 <= len(spec.boxes) <= 6


def _ray_hit(spec, o, yaw):
    u = np.array([math.cos(yaw), math.sin(yaw)])
    travelled = 0.0
    for _ in range(200):  # sphere tracing along the heading
        d, idx = nearest_obstacle(spec, o + travelled * u)
        if d < 1e-6:
            break
        travelled += float(d)
    return int(idx), travelled


def test_plain_wall_turn_faces_rich_and_has_the_plain_wall_one_to_one_and_a_half_metres_to_its_left():
    spec = load_map("training")
    t = get_task(spec, "plain_wall_turn")
    o = np.array([t.start_x, t.start_y])
    idx, _ = _ray_hit(spec, o, t.start_yaw_rad)
    assert idx < len(spec.walls) and spec.walls[idx].texture.kind == "rich"  # SLAM can initialise here
    idx, travelled = _ray_hit(spec, o, t.start_yaw_rad + math.pi / 2)  # after a 90 deg left turn in place
    assert idx < len(spec.walls) and spec.walls[idx].texture.kind == "plain"
    assert 1.0 <= travelled <= 1.5


def test_get_task_names_the_known_tasks():
    spec = load_map("map1")
    assert get_task(spec, "default").name == "default"
    with pytest.raises(MapFileError, match="default") as ei:
        get_task(spec, "defualt")
    assert ei.value.field == "tasks.defualt"


# --------------------------------------------------------- texture seeds
def test_texture_seeds_are_unique_per_surface_and_deterministic():
    for name in BUILTIN:
        a, b = load_map(name), load_map(name)
        seeds = [a.floor.seed] + [w.texture.seed for w in a.walls] + [x.texture.seed for x in a.boxes]
        assert len(set(seeds)) == len(seeds)
        assert seeds == [b.floor.seed] + [w.texture.seed for w in b.walls] + [x.texture.seed for x in b.boxes]
        assert a.walls[2].texture.seed == texture_seed(a.seed, WALL_SURFACE_BASE + 2)
    all_seeds = [w.texture.seed for n in BUILTIN for w in load_map(n).walls]
    assert len(set(all_seeds)) == len(all_seeds)  # built-in maps have distinct map seeds


def test_texture_seeds_follow_the_map_seed_and_adding_a_box_keeps_wall_seeds(tmp_path):
    s1 = load_map(write(tmp_path, GOOD, "a.toml"))
    s2 = load_map(write(tmp_path, GOOD.replace("seed = 3", "seed = 4"), "b.toml"))
    s3 = load_map(write(tmp_path, GOOD + "\n[[boxes]]\ncenter = [4.5, 1.0]\nsize = [0.3, 0.3]\n", "c.toml"))
    assert [w.texture.seed for w in s1.walls] != [w.texture.seed for w in s2.walls]
    assert [w.texture.seed for w in s1.walls] == [w.texture.seed for w in s3.walls]
    assert s3.boxes[1].texture.seed == texture_seed(3, BOX_SURFACE_BASE + 1)


def test_a_good_file_parses_with_units_converted(tmp_path):
    spec = load_map(write(tmp_path, GOOD))
    assert (spec.size_x_m, spec.size_y_m, spec.seed) == (6.0, 4.0, 3)
    assert spec.walls[1].texture.kind == "plain" and spec.walls[0].thickness_m == 0.15
    assert spec.boxes[0].yaw_rad == pytest.approx(math.radians(30.0))
    assert spec.tasks[0].goal_tolerance_m == 0.3 and spec.floor.kind == "sparse" and spec.ceiling is None
    assert len(spec.lights) == 1 and spec.lights[0].z == pytest.approx(0.95 * 2.5)  # documented default lights


def test_image_textures_resolve_relative_to_the_map_folder(tmp_path):
    from PIL import Image

    (tmp_path / "img").mkdir()
    Image.new("RGB", (8, 8), (10, 20, 30)).save(tmp_path / "img" / "brick.png")
    text = GOOD.replace('texture = "plain"', 'texture = "img/brick.png"') + '\n[ceiling]\ntexture = "img/brick.png"\n'
    spec = load_map(write(tmp_path, text))
    assert spec.walls[1].texture.kind == "image"
    assert Path(spec.walls[1].texture.image_path) == (tmp_path / "img" / "brick.png").resolve()
    assert spec.ceiling is not None and spec.ceiling.kind == "image"


# ------------------------------------------------------ validation errors
def test_syntax_error_names_the_line(tmp_path):
    e = bad(tmp_path, GOOD.replace("seed = 3", "seed = "), "line 4")
    assert "syntax" in e.problem


def test_unknown_key_suggests_the_closest_valid_key(tmp_path):
    e = bad(tmp_path, GOOD.replace('texture = "plain"', 'textur = "plain"'), "walls[1].textur")
    assert "did you mean 'texture'" in e.fix
    bad(tmp_path, GOOD + "\n[floors]\ntexture = 'rich'\n", "floors")
    e = bad(tmp_path, GOOD.replace("goal = [5.0, 3.0]", "goal = [5.0, 3.0]\ntolerance = 0.2"), "tasks.default.tolerance")
    assert "tolerance_m" in e.fix


@pytest.mark.parametrize(
    "old,new,field",
    [
        ('size = [6.0, 4.0]\n', "", "map.size"),
        ('name = "tiny"\n', "", "map.name"),
        ("segment = [6.0, 0.0, 6.0, 4.0]\n", "", "walls[1].segment"),
        ("goal = [5.0, 3.0]\n", "", "tasks.default.goal"),
        ("start = [1.0, 1.0, 0.0]\n", "", "tasks.default.start"),
        ("size = [0.6, 0.6]\n", "", "boxes[0].size"),
    ],
)
def test_missing_required_fields(tmp_path, old, new, field):
    e = bad(tmp_path, GOOD.replace(old, new, 1), field)
    assert "missing" in e.problem


def test_missing_map_table(tmp_path):
    bad(tmp_path, GOOD.replace('[map]\nname = "tiny"\nsize = [6.0, 4.0]\nseed = 3\n', ""), "map")


@pytest.mark.parametrize(
    "old,new,field",
    [
        ("size = [6.0, 4.0]", 'size = ["6", 4.0]', "map.size[0]"),
        ("size = [6.0, 4.0]", "size = [6.0, true]", "map.size[1]"),
        ("size = [6.0, 4.0]", "size = 6.0", "map.size"),
        ("size = [6.0, 4.0]", "size = [6.0, 4.0, 1.0]", "map.size"),
        ("yaw_deg = 30.0", "yaw_deg = nan", "boxes[0].yaw_deg"),
        ("yaw_deg = 30.0", "yaw_deg = inf", "boxes[0].yaw_deg"),
        ("start = [1.0, 1.0, 0.0]", "start = [1.0, -inf, 0.0]", "tasks.default.start[1]"),
        ("goal = [5.0, 3.0]", 'goal = "5, 3"', "tasks.default.goal"),
        ('name = "tiny"', "name = 7", "map.name"),
        ("seed = 3", "seed = 1.5", "map.seed"),
        ("seed = 3", "seed = -1", "map.seed"),
        ('texture = "plain"', "texture = 3", "walls[1].texture"),
    ],
)
def test_wrong_types_non_numeric_nan_and_inf(tmp_path, old, new, field):
    bad(tmp_path, GOOD.replace(old, new, 1), field)


@pytest.mark.parametrize(
    "old,new,field",
    [
        ("size = [6.0, 4.0]", "size = [6.0, 0.0]", "map.size[1]"),
        ("size = [6.0, 4.0]", "size = [-6.0, 4.0]", "map.size[0]"),
        ("size = [0.6, 0.6]", "size = [0.6, 0.0]", "boxes[0].size[1]"),
        ('texture = "plain"', 'texture = "plain"\nthickness_m = -0.1', "walls[1].thickness_m"),
        ('texture = "plain"', 'texture = "plain"\nheight_m = 0', "walls[1].height_m"),
        ("goal = [5.0, 3.0]", "goal = [5.0, 3.0]\ntolerance_m = 0.0", "tasks.default.tolerance_m"),
    ],
)
def test_negative_or_zero_sizes(tmp_path, old, new, field):
    bad(tmp_path, GOOD.replace(old, new, 1), field)


def test_zero_length_wall(tmp_path):
    e = bad(tmp_path, GOOD.replace("segment = [6.0, 0.0, 6.0, 4.0]", "segment = [6.0, 1.0, 6.0, 1.0]"), "walls[1].segment")
    assert "zero length" in e.problem


def test_wall_or_box_outside_the_world(tmp_path):
    e = bad(tmp_path, GOOD.replace("segment = [6.0, 0.0, 6.0, 4.0]", "segment = [6.0, 0.0, 6.5, 4.0]"), "walls[1].segment")
    assert "outside the world" in e.problem
    bad(tmp_path, GOOD.replace("center = [3.0, 2.0]", "center = [5.9, 2.0]"), "boxes[0].center")


@pytest.mark.parametrize(
    "old,new,field,words",
    [
        ("start = [1.0, 1.0, 0.0]", "start = [1.0, 0.05, 0.0]", "tasks.default.start", "inside obstacle walls[0]"),
        # 0.2 m from the wall's centre line = 0.125 m from its surface: inside the robot-radius margin
        ("start = [1.0, 1.0, 0.0]", "start = [1.0, 3.8, 0.0]", "tasks.default.start", "inside obstacle walls[2]"),
        ("goal = [5.0, 3.0]", "goal = [3.1, 2.1]", "tasks.default.goal", "inside obstacle boxes[0]"),
        ("goal = [5.0, 3.0]", "goal = [7.0, 3.0]", "tasks.default.goal", "outside the world"),
        ("start = [1.0, 1.0, 0.0]", "start = [-1.0, 1.0, 0.0]", "tasks.default.start", "outside the world"),
    ],
)
def test_start_or_goal_in_an_obstacle_or_outside_the_world(tmp_path, old, new, field, words):
    e = bad(tmp_path, GOOD.replace(old, new, 1), field)
    assert words in e.problem


def test_start_just_outside_the_robot_margin_is_accepted(tmp_path):
    # wall surface at y = 3.925; 3.925 - 0.19 = 3.735 leaves 0.19 m > robot radius 0.18 m
    spec = load_map(write(tmp_path, GOOD.replace("start = [1.0, 1.0, 0.0]", "start = [1.0, 3.735, 0.0]")))
    assert spec.tasks[0].start_y == 3.735


def test_unknown_texture_class(tmp_path):
    e = bad(tmp_path, GOOD.replace('texture = "plain"', 'texture = "plian"'), "walls[1].texture")
    assert "unknown texture class" in e.problem and "did you mean 'plain'" in e.fix
    bad(tmp_path, GOOD + '\n[floor]\ntexture = "marble"\n', "floor.texture")


def test_missing_texture_image(tmp_path):
    e = bad(tmp_path, GOOD.replace('texture = "plain"', 'texture = "textures/nope.png"'), "walls[1].texture")
    assert "not found" in e.problem and str(tmp_path / "textures" / "nope.png") in e.problem


def test_duplicate_task_names(tmp_path):
    e = bad(tmp_path, GOOD + "\n[tasks.default]\nstart = [1.0, 2.0, 0.0]\ngoal = [5.0, 1.0]\n", "tasks.default")
    assert "duplicate task name" in e.problem and "line" in e.problem


def test_unknown_map_name_lists_the_known_ones():
    with pytest.raises(MapFileError) as ei:
        load_map("mapp1")
    e = ei.value
    assert e.file == "mapp1" and e.field == "name"
    assert all(n in e.fix for n in BUILTIN) and "did you mean 'map1'" in e.fix


def test_missing_file_and_non_utf8_file(tmp_path):
    with pytest.raises(MapFileError) as ei:
        load_map(tmp_path / "absent.toml")
    assert ei.value.field == "<file>" and "absent.toml" in str(ei.value)
    p = tmp_path / "latin1.toml"
    p.write_bytes(b'[map]\nname = "caf\xe9"\n')
    with pytest.raises(MapFileError) as ei:
        load_map(p)
    assert ei.value.field == "<file>" and "UTF-8" in ei.value.problem


_KEYS = ["size", "seed", "segment", "center", "yaw_deg", "start", "goal", "texture", "name", "tolerance_m"]
_VALUES = st.one_of(
    st.integers(-5, 50).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(['"rich"', '"x.png"', "true", "[]", "[1.0]", "[1.0, 2.0]", "[1, 2, 3, 4]", "{}", '""', "[[1]]"]),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(_KEYS), value=_VALUES, nth=st.integers(0, 3))
def test_fuzzed_values_raise_only_map_file_errors(tmp_path, key, value, nth):
    lines = GOOD.splitlines()
    hits = [i for i, ln in enumerate(lines) if ln.startswith(f"{key} =")]
    if hits:
        lines[hits[nth % len(hits)]] = f"{key} = {value}"
    p = tmp_path / "fuzz.toml"
    p.write_text("\n".join(lines) + "\n")
    try:
        load_map(p)
    except MapFileError as e:
        assert e.file == str(p) and e.field and "<unknown>" != e.field


# --------------------------------------------------------- describe, draw
def test_describe_map_counts_walls_by_texture_class_boxes_and_tasks(tmp_path):
    text = describe_map(load_map(write(tmp_path, GOOD)))
    assert "6 m x 4 m" in text
    assert "walls: 4 [2 rich (10.0 m), 1 sparse (6.0 m), 1 plain (4.0 m)]" in text
    assert "boxes: 1" in text and "tasks: 1" in text and "default: start (1, 1, 0 deg) -> goal (5, 3)" in text


def test_draw_map_png_colours_walls_by_texture_class(tmp_path):
    from PIL import Image

    from splam_filter.sim.topdown import TEXTURE_COLOURS, draw_map_png

    spec = load_map(write(tmp_path, GOOD))
    out = draw_map_png(spec, tmp_path / "pics" / "tiny.png", px_per_m=40)
    img = np.asarray(Image.open(out).convert("RGB"))
    assert img.shape[1] > 6 * 40 and img.shape[0] > 4 * 40
    colours = {tuple(c) for c in img.reshape(-1, 3)}
    for kind in ("rich", "sparse", "plain"):
        assert TEXTURE_COLOURS[kind] in colours


def test_draw_map_png_draws_trajectories_over_the_map(tmp_path):
    from PIL import Image

    from splam_filter.core.errors import InvalidInputError
    from splam_filter.sim.topdown import PathOverlay, draw_map_png

    spec = load_map(write(tmp_path, GOOD))
    magenta = (255, 0, 255)  # a colour nothing else on the picture uses
    plain = np.asarray(Image.open(draw_map_png(spec, tmp_path / "a.png")).convert("RGB"))
    assert magenta not in {tuple(c) for c in plain.reshape(-1, 3)}
    ov = PathOverlay("naive seed 0", [[1.0, 1.0], [3.0, 2.0]], magenta, mark=(3.0, 2.0))
    img = np.asarray(Image.open(draw_map_png(spec, tmp_path / "b.png", paths=[ov], title="t")).convert("RGB"))
    assert img.shape == plain.shape and (img == np.array(magenta)).all(axis=2).sum() > 40
    with pytest.raises(InvalidInputError, match="finite"):
        draw_map_png(spec, tmp_path / "c.png", paths=[PathOverlay("bad", [[0.0, float("nan")]])])


def test_the_example_in_docs_maps_md_is_a_valid_map(tmp_path):
    import re

    from PIL import Image

    doc = Path(__file__).resolve().parents[2] / "docs" / "MAPS.md"
    if not doc.is_file():
        pytest.skip("docs/MAPS.md not present")
    block = re.search(r"```toml\n(.*?)```", doc.read_text(), re.S)
    assert block is not None
    (tmp_path / "images").mkdir()
    Image.new("RGB", (16, 16), (200, 10, 10)).save(tmp_path / "images" / "poster.png")
    spec = load_map(write(tmp_path, block.group(1), "lab.toml"))
    assert spec.name == "lab" and len(spec.walls) == 5 and spec.walls[2].texture.kind == "image"


def test_an_explicit_empty_light_list_means_no_lights(tmp_path):
    spec = load_map(write(tmp_path, "lights = []\n" + GOOD))
    assert spec.lights == ()
    e = bad(tmp_path, GOOD + "\n[[lights]]\nposition = [1.0, 1.0, 0.0]\n", "lights[0].position[2]")
    assert "> 0" in e.problem
    bad(tmp_path, GOOD + "\n[[lights]]\nposition = [1.0, 1.0, 2.0]\nintensity = 1.5\n", "lights[0].intensity")


def test_tasks_written_as_an_array_and_huge_integers_are_reported(tmp_path):
    text = GOOD.replace("[tasks.default]", "[[tasks]]")
    e = bad(tmp_path, text, "tasks")
    assert "[tasks.<name>]" in e.fix
    bad(tmp_path, GOOD.replace("yaw_deg = 30.0", "yaw_deg = " + "9" * 400), "boxes[0].yaw_deg")
