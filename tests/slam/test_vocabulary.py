"""The DBoW2 vocabulary: clustering, text format, shipped file and its cache."""

from __future__ import annotations

import gzip
import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, InvalidInputError, VocabularyError
from splam_filter.slam import vocabulary as V


def _clustered_descriptors(rng: np.random.Generator, n_images: int, per_image: int, n_modes: int = 40) -> list[np.ndarray]:
    """Descriptors around a few random binary modes (a few flipped bits each)."""
    modes = np.unpackbits(rng.integers(0, 256, (n_modes, 32), dtype=np.uint8), axis=1)
    sets = []
    for _ in range(n_images):
        m = modes[rng.integers(0, n_modes, per_image)]
        flip = rng.random(m.shape) < 0.05
        sets.append(np.packbits(m ^ flip, axis=1))
    return sets


@pytest.fixture(scope="module")
def small_tree() -> tuple[V.VocabularyTree, list[np.ndarray]]:
    sets = _clustered_descriptors(np.random.default_rng(1), 12, 150)
    return V.build_tree(sets, V.VocabularyBuildConfig(k=4, L=5, seed=3)), sets


def test_hamming_matches_bit_count():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (50, 32), dtype=np.uint8)
    b = rng.integers(0, 256, (50, 32), dtype=np.uint8)
    ref = np.unpackbits(a ^ b, axis=1).sum(axis=1)
    assert np.array_equal(V.hamming(a, b), ref)


def test_tree_structure(small_tree):
    tree, _ = small_tree
    assert tree.parent[0] == -1
    assert np.all(tree.parent[1:] < np.arange(1, tree.n_nodes))  # parents precede children
    n_children = np.bincount(tree.parent[1:], minlength=tree.n_nodes)
    assert n_children.max() <= tree.k
    assert np.all(n_children[tree.is_leaf] == 0)
    assert np.all(n_children[~tree.is_leaf] > 0)
    depths = tree.depths()
    assert depths[tree.is_leaf].min() >= tree.L - V.ORBSLAM_LEVELS_UP  # ORB-SLAM3's grouping level is defined
    assert depths.max() <= tree.L
    assert np.all(tree.weight[~tree.is_leaf] == 0)


def test_idf_weights_count_images(small_tree):
    tree, sets = small_tree
    words = [set(tree.transform(s).tolist()) for s in sets]
    for w in list(words[0])[:20]:
        n_i = sum(w in ws for ws in words)
        assert tree.weight[w] == pytest.approx(math.log(len(sets) / n_i))


def test_build_is_deterministic_for_a_seed():
    sets = _clustered_descriptors(np.random.default_rng(2), 5, 80)
    a = V.build_tree(sets, V.VocabularyBuildConfig(k=3, L=5, seed=7))
    b = V.build_tree(sets, V.VocabularyBuildConfig(k=3, L=5, seed=7))
    assert np.array_equal(a.descriptors, b.descriptors) and np.array_equal(a.parent, b.parent)


def test_medians_beat_random_centres(small_tree):
    """k-majority centres sit closer to their descriptors than random descriptors would."""
    tree, sets = small_tree
    desc = np.concatenate(sets)
    words = tree.transform(desc)
    d_word = V.hamming(desc, tree.descriptors[words]).mean()
    d_rand = V.hamming(desc, desc[np.random.default_rng(0).permutation(len(desc))]).mean()
    assert d_word < 0.5 * d_rand


def test_text_roundtrip(tmp_path, small_tree):
    tree, _ = small_tree
    p = V.write_text(tree, tmp_path / "voc.txt")
    text = p.read_text()
    assert text.splitlines()[0] == "4 5 0 0"
    assert not text.endswith("\n")  # ORB-SLAM3 would read a trailing newline as a bogus node
    line = text.splitlines()[1].split()
    assert len(line) == 3 + 32
    back = V.read_text(p)
    assert back.n_nodes == tree.n_nodes and back.k == 4 and back.L == 5
    assert np.array_equal(back.parent, tree.parent) and np.array_equal(back.descriptors, tree.descriptors)
    assert np.array_equal(back.is_leaf, tree.is_leaf)
    np.testing.assert_allclose(back.weight, tree.weight, rtol=1e-5)


@pytest.mark.parametrize(
    "mutate, words",
    [
        (lambda ls: ["10 6"] + ls[1:], "line 1"),
        (lambda ls: ls + [""], "empty line"),
        (lambda ls: [ls[0], "5 " + ls[1].split(" ", 1)[1]] + ls[2:], "does not precede"),
        (lambda ls: [ls[0]] + [ls[1].rsplit(" ", 1)[0]] + ls[2:], "numbers"),
        (lambda ls: [ls[0]] + [ln.split(" ", 1)[0] + " 0 " + ln.split(" ", 2)[2] for ln in ls[1:]], "no children"),
        (lambda ls: [ls[0]] + [" ".join(["0"] + ln.split()[1:]) for ln in ls[1:]], "children"),
    ],
)
def test_malformed_files_are_rejected_with_the_fix(tmp_path, small_tree, mutate, words):
    tree, _ = small_tree
    lines = V.write_text(tree, tmp_path / "voc.txt").read_text().split("\n")
    bad = tmp_path / "bad.txt"
    bad.write_text("\n".join(mutate(lines)))
    with pytest.raises(VocabularyError, match=words) as e:
        V.read_text(bad)
    assert V.REBUILD_COMMAND in str(e.value)


def test_missing_file(tmp_path):
    with pytest.raises(VocabularyError, match="does not exist"):
        V.read_text(tmp_path / "nope.txt")
    with pytest.raises(VocabularyError, match="does not exist"):
        V.check_vocabulary_file(tmp_path / "nope.txt")


def test_config_rejects_shallow_trees_and_bad_input():
    with pytest.raises(ConfigError, match="too shallow"):
        V.VocabularyBuildConfig(L=4)
    with pytest.raises(ConfigError):
        V.VocabularyBuildConfig(k=1)
    with pytest.raises(InvalidInputError):
        V.build_tree([np.zeros((5, 32), np.uint8)])


def test_extract_orb_descriptors():
    rng = np.random.default_rng(0)
    import cv2

    img = cv2.resize(rng.integers(0, 255, (60, 80), dtype=np.uint8), (640, 480), interpolation=cv2.INTER_CUBIC)
    d = V.extract_orb_descriptors(np.dstack([img] * 3))
    assert d.dtype == np.uint8 and d.shape[1] == 32 and 500 <= len(d) <= 1000
    assert V.extract_orb_descriptors(np.zeros((100, 100), np.uint8)).shape == (0, 32)
    with pytest.raises(InvalidInputError):
        V.extract_orb_descriptors(np.zeros((10, 10), np.float32))


def test_build_vocabulary_function_writes_gz(tmp_path):
    import cv2

    rng = np.random.default_rng(4)
    imgs = [cv2.resize(rng.integers(0, 255, (40, 50), dtype=np.uint8), (320, 240), interpolation=cv2.INTER_CUBIC) for _ in range(4)]
    out = V.build_vocabulary(imgs, k=5, L=5, seed=1, out_path=tmp_path / "v.txt.gz")
    tree = V.read_text(out)
    assert tree.k == 5 and tree.L == 5 and tree.n_words > 50


# ------------------------------------------------------------- shipped file
@pytest.fixture(scope="module")
def shipped_tree() -> V.VocabularyTree:
    if not V.SHIPPED_VOCABULARY_GZ.is_file():
        pytest.fail(f"the shipped vocabulary {V.SHIPPED_VOCABULARY_GZ} is missing; run {V.REBUILD_COMMAND}")
    return V.read_text(V.SHIPPED_VOCABULARY_GZ)


def test_shipped_vocabulary_format(shipped_tree):
    t = shipped_tree
    with gzip.open(V.SHIPPED_VOCABULARY_GZ, "rt") as f:
        assert f.readline().split() == ["10", "6", "0", "0"]
    assert (t.k, t.L) == (10, 6)
    assert 20_000 <= t.n_words <= 200_000
    assert t.n_nodes <= (10**7 - 1) // 9
    n_children = np.bincount(t.parent[1:], minlength=t.n_nodes)
    assert n_children.max() <= 10
    assert t.depths()[t.is_leaf].min() >= 2
    assert np.all(t.weight[t.is_leaf] >= 0) and np.mean(t.weight[t.is_leaf] > 0) > 0.95


def test_shipped_vocabulary_cache_and_checksum(tmp_path, monkeypatch):
    monkeypatch.setenv("SPLAM_FILTER_CACHE", str(tmp_path / "cache"))
    p = V.shipped_vocabulary_path()
    assert p.parent == tmp_path / "cache" and p.is_file()
    assert V.shipped_vocabulary_path() == p  # cached
    p.write_text("10 6 0 0\ncorrupt")  # a damaged cache is replaced
    p2 = V.shipped_vocabulary_path()
    assert p2 == p and p.stat().st_size > 1000
    bad_sum = tmp_path / "bad.sha256"
    bad_sum.write_text("0" * 64 + "\n")
    monkeypatch.setattr(V, "SHIPPED_VOCABULARY_SHA256", bad_sum)
    with pytest.raises(VocabularyError, match="corrupt"):
        V.shipped_vocabulary_path()
    monkeypatch.setattr(V, "SHIPPED_VOCABULARY_GZ", tmp_path / "missing.txt.gz")
    with pytest.raises(VocabularyError, match="build_vocabulary"):
        V.shipped_vocabulary_path()


def test_build_script_with_a_tiny_budget(tmp_path):
    """scripts/build_vocabulary.py end to end (warped textures, 4 frames): writes the gz and its checksum."""
    import hashlib
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "scripts" / "build_vocabulary.py"
    spec = importlib.util.spec_from_file_location("build_vocabulary_script", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "tiny.txt.gz"
    stats = mod.main(["--source", "warps", "--frames", "4", "--L", "5", "--max-descriptors", "3000", "--out", str(out)])
    assert stats["source"] == "warps" and stats["frames"] == 4
    tree = V.read_text(out)
    assert (tree.k, tree.L) == (10, 5) and tree.n_nodes == stats["nodes"]
    sha = (tmp_path / "tiny.sha256").read_text().split()[0]
    with gzip.open(out, "rb") as f:
        assert hashlib.sha256(f.read()).hexdigest() == sha == stats["sha256"]
