"""The project's own DBoW2 ORB vocabulary: building, writing, checking, shipping.

ORB-SLAM3 needs a bag-of-words vocabulary of ORB descriptors (it uses it to
match features between keyframes, to relocalise and to close loops).  The
upstream ``ORBvoc.txt`` is not redistributed with pyorbslam3 and cannot be
downloaded here, so the project builds its own from frames rendered from its
procedural textures (``scripts/build_vocabulary.py``) and ships it compressed
as ``splam_filter/data/vocab/splam_orbvoc.txt.gz``.

Format (DBoW2 text, as read by ORB-SLAM3's ``loadFromTextFile``):

* a header line ``k L scoring weighting`` (``10 6 0 0``: branching factor,
  depth, L1-norm scoring, TF-IDF weighting);
* one line per node except the root, in id order (node ids are 1, 2, ...;
  the root is 0): ``parent_id is_leaf d0 ... d31 weight``, the 32 descriptor
  bytes as decimal integers; a parent always precedes its children.
  Leaves (words) carry the IDF weight ``ln(N / n_i)`` (N training images,
  n_i of them containing the word); inner nodes weigh 0.
* no trailing newline: ORB-SLAM3's reader loops on ``!eof()`` and would turn
  a trailing empty line into a bogus child of the root.

Tree: hierarchical k-majority clustering (k-medians under the Hamming
distance, the binary analogue of k-means) with seeded k-means++ seeding.
Depth matters: ORB-SLAM3 groups features at tree level ``L - 4`` when it
searches for matches; with ``L <= 4`` every feature falls in the root and
local mapping stalls.  Hence the defaults k = 10, L = 6, and every leaf sits at
depth >= ``L - 4`` (DBoW2 leaves the grouping node undefined for shallower
leaves).
"""

from __future__ import annotations

import gzip
import hashlib
import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError, VocabularyError

#: descriptor length of ORB in bytes
DESCRIPTOR_BYTES = 32
#: ORB-SLAM3 groups features this many levels above the leaves
ORBSLAM_LEVELS_UP = 4

_DATA_DIR = Path(__file__).resolve().parents[1] / "data" / "vocab"
#: the shipped vocabulary (gzip of the DBoW2 text file)
SHIPPED_VOCABULARY_GZ = _DATA_DIR / "splam_orbvoc.txt.gz"
#: sha256 of the decompressed shipped vocabulary, one hex line
SHIPPED_VOCABULARY_SHA256 = _DATA_DIR / "splam_orbvoc.sha256"

REBUILD_COMMAND = "python scripts/build_vocabulary.py"

_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamming distances between (..., 32) uint8 descriptors (broadcasting), as int."""
    return _POPCOUNT[np.bitwise_xor(a, b)].sum(axis=-1, dtype=np.int64)


# ---------------------------------------------------------------- features
@dataclass(frozen=True)
class OrbFeatureConfig:
    """cv2.ORB parameters used to extract training descriptors.

    Defaults mirror ORB-SLAM3's monocular extractor: 1000 features, 8 levels,
    scale factor 1.2, FAST threshold 20 (ORB-SLAM3 falls back to 7 in
    low-contrast cells; ``min_fast_threshold`` adds such features when the
    first pass finds fewer than ``n_features``), patch size 31.
    """

    n_features: int = 1000
    n_levels: int = 8
    scale_factor: float = 1.2
    fast_threshold: int = 20
    min_fast_threshold: int = 7

    def __post_init__(self) -> None:
        if self.n_features < 10 or self.n_levels < 1 or not (1.0 < self.scale_factor <= 2.0):
            raise ConfigError(f"invalid OrbFeatureConfig: {self}")
        if not (1 <= self.min_fast_threshold <= self.fast_threshold <= 255):
            raise ConfigError("OrbFeatureConfig needs 1 <= min_fast_threshold <= fast_threshold <= 255")


def extract_orb_descriptors(image: np.ndarray, config: OrbFeatureConfig = OrbFeatureConfig()) -> np.ndarray:
    """ORB descriptors of one image (RGB (H, W, 3) or grey (H, W) uint8) -> (n, 32) uint8."""
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise InvalidInputError(f"extract_orb_descriptors needs a uint8 (H, W) or (H, W, 3) image, got {img.dtype} {img.shape}")
    grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
    out = []
    for th in (config.fast_threshold, config.min_fast_threshold):
        orb = cv2.ORB_create(
            nfeatures=config.n_features,
            scaleFactor=config.scale_factor,
            nlevels=config.n_levels,
            edgeThreshold=19,
            patchSize=31,
            fastThreshold=th,
        )
        _, desc = orb.detectAndCompute(grey, None)
        if desc is not None and len(desc) >= config.n_features // 2:
            return np.ascontiguousarray(desc, dtype=np.uint8)
        if desc is not None:
            out = [desc]
    return np.ascontiguousarray(out[0], dtype=np.uint8) if out else np.zeros((0, DESCRIPTOR_BYTES), np.uint8)


# -------------------------------------------------------------------- tree
@dataclass(frozen=True, eq=False)
class VocabularyTree:
    """A DBoW2 vocabulary in memory.  Node 0 is the root.

    ``parent``: (M,) int, parent id (-1 for the root).  ``is_leaf``: (M,) bool.
    ``descriptors``: (M, 32) uint8 (zeros for the root).  ``weight``: (M,)
    float, IDF for leaves, 0 elsewhere.  ``k``, ``L``: branching factor and depth.
    """

    k: int
    L: int
    parent: np.ndarray
    is_leaf: np.ndarray
    descriptors: np.ndarray
    weight: np.ndarray
    scoring: int = 0  # L1 norm
    weighting: int = 0  # TF-IDF

    @property
    def n_nodes(self) -> int:
        """Nodes including the root."""
        return int(self.parent.size)

    @property
    def n_words(self) -> int:
        return int(self.is_leaf.sum())

    def depths(self) -> np.ndarray:
        d = np.zeros(self.n_nodes, dtype=int)
        for i in range(1, self.n_nodes):  # parents precede children
            d[i] = d[self.parent[i]] + 1
        return d

    def transform(self, descriptors: np.ndarray) -> np.ndarray:
        """Word node ids (M-index) of (n, 32) descriptors, descending as DBoW2 does."""
        desc = np.asarray(descriptors, dtype=np.uint8).reshape(-1, DESCRIPTOR_BYTES)
        children = _children_lists(self.parent)
        node = np.zeros(len(desc), dtype=np.int64)
        active = ~self.is_leaf[node]
        while np.any(active):
            for nid in np.unique(node[active]):
                sel = np.flatnonzero(active & (node == nid))
                ch = children[nid]
                d = hamming(desc[sel, None, :], self.descriptors[ch][None, :, :])
                node[sel] = ch[np.argmin(d, axis=1)]  # first minimum, like DBoW2
            active = ~self.is_leaf[node]
        return node


def _children_lists(parent: np.ndarray) -> list[np.ndarray]:
    order = np.argsort(parent[1:], kind="stable") + 1
    counts = np.bincount(parent[1:], minlength=parent.size)
    starts = np.concatenate([[0], np.cumsum(counts)])
    return [order[starts[i] : starts[i + 1]] for i in range(parent.size)]


def _assign(bits: np.ndarray, pop: np.ndarray, centers_bits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest centre (first minimum) and its Hamming distance for (n, 256) bit rows."""
    cb = centers_bits.astype(np.float32)
    cpop = cb.sum(axis=1)
    n = bits.shape[0]
    labels = np.empty(n, dtype=np.int64)
    dist = np.empty(n, dtype=np.float32)
    step = 32768
    for s in range(0, n, step):
        x = bits[s : s + step].astype(np.float32)
        d = pop[s : s + step, None] + cpop[None, :] - 2.0 * (x @ cb.T)
        labels[s : s + step] = np.argmin(d, axis=1)
        dist[s : s + step] = np.take_along_axis(d, labels[s : s + step, None], axis=1)[:, 0]
    return labels, np.rint(dist)


def _kmajority(bits: np.ndarray, pop: np.ndarray, k: int, rng: np.random.Generator, max_iter: int) -> tuple[np.ndarray, np.ndarray]:
    """k-medians of binary rows: k-means++ seeding (prob ~ D^2), majority-vote centres.

    Returns (centres (c, 256) uint8 bits, labels (n,)), c <= k (fewer when
    the rows have fewer distinct values; empty clusters are dropped).
    """
    n = bits.shape[0]
    centers = [bits[int(rng.integers(n))]]
    _, dmin = _assign(bits, pop, np.asarray(centers))
    while len(centers) < k:
        w = dmin.astype(np.float64) ** 2
        total = w.sum()
        if total <= 0:
            break
        centers.append(bits[int(rng.choice(n, p=w / total))])
        _, d_new = _assign(bits, pop, np.asarray(centers[-1:]))
        dmin = np.minimum(dmin, d_new)
    C = np.asarray(centers, dtype=np.uint8)
    labels = None
    for _ in range(max_iter):
        new_labels, _ = _assign(bits, pop, C)
        if labels is not None and np.array_equal(new_labels, labels):
            break
        labels = new_labels
        counts = np.bincount(labels, minlength=len(C))
        keep = counts > 0
        sums = np.zeros((len(C), bits.shape[1]), dtype=np.int64)
        _grouped_sum(bits, labels, len(C), sums)
        C = (2 * sums[keep] >= counts[keep, None]).astype(np.uint8)
        if not np.all(keep):
            labels = None  # ids shifted; reassign
    labels, _ = _assign(bits, pop, C)
    counts = np.bincount(labels, minlength=len(C))
    keep = np.flatnonzero(counts > 0)
    remap = np.full(len(C), -1)
    remap[keep] = np.arange(keep.size)
    return C[keep], remap[labels]


def _grouped_sum(bits: np.ndarray, labels: np.ndarray, c: int, out: np.ndarray) -> None:
    for j in range(c):
        m = labels == j
        if np.any(m):
            out[j] = bits[m].sum(axis=0, dtype=np.int64)


@dataclass(frozen=True)
class VocabularyBuildConfig:
    """Tree shape and clustering budget.

    Defaults: k = 10, L = 6 (ORB-SLAM3's ORBvoc shape).  ``max_descriptors``:
    the tree is clustered from a seeded random subset of at most this many
    descriptors (the bottom levels end with about one descriptor per word,
    so this bounds the word count and the file size: 60k gives ~50k words,
    a few MB compressed); the IDF weights are computed from all of them.
    """

    k: int = 10
    L: int = 6
    max_iter: int = 25
    seed: int = 0
    max_descriptors: int = 60_000

    def __post_init__(self) -> None:
        if not (2 <= self.k <= 20):
            raise ConfigError(f"vocabulary k must be in [2, 20] (DBoW2 limit), got {self.k}")
        if not (1 <= self.L <= 10):
            raise ConfigError(f"vocabulary L must be in [1, 10] (DBoW2 limit), got {self.L}")
        if self.L <= ORBSLAM_LEVELS_UP:
            raise ConfigError(
                f"vocabulary L={self.L} is too shallow for ORB-SLAM3, which groups features {ORBSLAM_LEVELS_UP} levels "
                "above the leaves (every feature would fall in the root and local mapping stalls); use L >= 5 (default 6)"
            )
        if self.max_iter < 1:
            raise ConfigError("max_iter must be >= 1")
        if self.max_descriptors < self.k:
            raise ConfigError(f"max_descriptors must be >= k, got {self.max_descriptors}")


def build_tree(descriptor_sets: Sequence[np.ndarray], config: VocabularyBuildConfig = VocabularyBuildConfig()) -> VocabularyTree:
    """Cluster the descriptors of the training images into a :class:`VocabularyTree`.

    ``descriptor_sets``: one (n_i, 32) uint8 array per training image (the
    IDF weights count images).  Deterministic for ``config.seed``.
    """
    sets = [np.asarray(d, dtype=np.uint8).reshape(-1, DESCRIPTOR_BYTES) for d in descriptor_sets]
    sets_nonempty = [d for d in sets if len(d)]
    if len(sets_nonempty) < 2:
        raise InvalidInputError("build_tree needs descriptors from at least 2 images")
    rng = np.random.default_rng(config.seed)
    desc = np.concatenate(sets_nonempty)
    image_of = np.concatenate([np.full(len(d), i) for i, d in enumerate(sets_nonempty)])
    if len(desc) > config.max_descriptors:
        pick = np.sort(rng.choice(len(desc), size=config.max_descriptors, replace=False))
        desc, image_of = desc[pick], image_of[pick]
    bits = np.unpackbits(desc, axis=1)
    pop = bits.sum(axis=1).astype(np.float32)
    k, L = config.k, config.L
    min_leaf_depth = max(1, L - ORBSLAM_LEVELS_UP)

    parent = [-1]
    node_desc = [np.zeros(DESCRIPTOR_BYTES, np.uint8)]
    is_leaf = [False]
    leaf_members: dict[int, np.ndarray] = {}
    frontier = [(0, np.arange(len(desc)))]  # (node id, member rows), breadth first
    for depth in range(1, L + 1):
        next_frontier = []
        for nid, rows in frontier:
            if len(rows) == 1 or (np.all(bits[rows] == bits[rows[0]])):
                groups = [rows]  # one distinct descriptor: a chain down to the min leaf depth
                centres = [np.packbits(bits[rows[0]])]
            elif len(rows) <= k:
                uniq, inv = np.unique(desc[rows], axis=0, return_inverse=True)
                inv = inv.reshape(-1)
                groups = [rows[inv == j] for j in range(len(uniq))]
                centres = list(uniq)
            else:
                C, labels = _kmajority(bits[rows], pop[rows], k, rng, config.max_iter)
                order = np.argsort(labels, kind="stable")
                splits = np.cumsum(np.bincount(labels, minlength=len(C)))[:-1]
                groups = np.split(rows[order], splits)
                centres = list(np.packbits(C, axis=1))
            for g, c in zip(groups, centres):
                cid = len(parent)
                parent.append(nid)
                node_desc.append(np.asarray(c, dtype=np.uint8))
                single = len(g) == 1 or bool(np.all(bits[g] == bits[g[0]]))
                leaf = depth == L or (single and depth >= min_leaf_depth)
                is_leaf.append(leaf)
                if leaf:
                    leaf_members[cid] = g
                else:
                    next_frontier.append((cid, g))
        frontier = next_frontier
    n_nodes = len(parent)
    weight = np.zeros(n_nodes)
    n_images = len(sets_nonempty)
    for cid, g in leaf_members.items():
        n_i = np.unique(image_of[g]).size
        weight[cid] = math.log(n_images / n_i)
    tree = VocabularyTree(
        k=k,
        L=L,
        parent=np.asarray(parent, dtype=np.int64),
        is_leaf=np.asarray(is_leaf, dtype=bool),
        descriptors=np.asarray(node_desc, dtype=np.uint8),
        weight=weight,
    )
    _refine_weights(tree, sets_nonempty)
    return tree


def _refine_weights(tree: VocabularyTree, sets: Sequence[np.ndarray]) -> None:
    """IDF from how DBoW2 will actually quantise the training images (greedy descent).

    The cluster membership and the greedy descent differ for a few
    descriptors, so the weights are recomputed through :meth:`transform`, as
    DBoW2's ``setNodeWeights`` does.  Words no training image reaches keep
    their cluster-based weight.
    """
    desc = np.concatenate(sets)
    image_of = np.concatenate([np.full(len(d), i) for i, d in enumerate(sets)])
    words = tree.transform(desc)
    pairs = np.unique(words * len(sets) + image_of)
    n_i = np.bincount(pairs // len(sets), minlength=tree.n_nodes)
    reached = n_i > 0
    tree.weight[reached] = np.log(len(sets) / n_i[reached])


# ---------------------------------------------------------------- text I/O
def write_text(tree: VocabularyTree, path: str | Path) -> Path:
    """Write the DBoW2 text format (see the module docstring); no trailing newline."""
    p = Path(path)
    lines = [f"{tree.k} {tree.L} {tree.scoring} {tree.weighting}"]
    for i in range(1, tree.n_nodes):
        d = " ".join(map(str, tree.descriptors[i].tolist()))
        lines.append(f"{int(tree.parent[i])} {1 if tree.is_leaf[i] else 0} {d} {tree.weight[i]:.6g}")
    p.write_text("\n".join(lines))
    return p


def read_text(path: str | Path) -> VocabularyTree:
    """Parse and check a DBoW2 text vocabulary; :class:`VocabularyError` names what is wrong.

    Checks: the header, 32 bytes per node in 0..255, parents that precede
    their children, at most ``k`` children per inner node, every inner node
    has a child, leaves have none, the node count fits ORB-SLAM3's reserve of
    (k^(L+1) - 1) / (k - 1) (its word pointers dangle past it), finite weights.
    """
    p = Path(path)
    fix = f"rebuild it with `{REBUILD_COMMAND}` or pass a valid DBoW2 text vocabulary"
    if not p.is_file():
        raise VocabularyError(f"vocabulary file {p} does not exist; {fix}")
    opener = gzip.open if p.suffix == ".gz" else open
    try:
        with opener(p, "rt") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError, EOFError) as e:
        raise VocabularyError(f"vocabulary file {p} cannot be read ({e}); {fix}") from e
    lines = text.split("\n")
    head = lines[0].split()
    if len(head) != 4 or not all(h.lstrip("-").isdigit() for h in head):
        raise VocabularyError(f"{p}: line 1 must be 'k L scoring weighting' (e.g. '10 6 0 0'), got {lines[0][:60]!r}; {fix}")
    k, L, scoring, weighting = map(int, head)
    if not (2 <= k <= 20 and 1 <= L <= 10 and 0 <= scoring <= 5 and 0 <= weighting <= 3):
        raise VocabularyError(f"{p}: header values out of DBoW2's range (k 2..20, L 1..10, scoring 0..5, weighting 0..3): {head}; {fix}")
    body = [ln for ln in lines[1:]]
    if body and body[-1].strip() == "":
        raise VocabularyError(f"{p}: ends with an empty line, which ORB-SLAM3 reads as a bogus node; {fix}")
    if not body:
        raise VocabularyError(f"{p}: has no nodes; {fix}")
    try:
        table = np.array([ln.split() for ln in body], dtype=np.float64)
    except ValueError as e:
        raise VocabularyError(f"{p}: every node line needs {3 + DESCRIPTOR_BYTES} numbers ({e}); {fix}") from e
    if table.ndim != 2 or table.shape[1] != 3 + DESCRIPTOR_BYTES:
        raise VocabularyError(f"{p}: every node line needs 'parent is_leaf d0..d31 weight' ({3 + DESCRIPTOR_BYTES} numbers); {fix}")
    n = table.shape[0] + 1
    cap = (k ** (L + 1) - 1) // (k - 1)
    if n > cap:
        raise VocabularyError(f"{p}: {n} nodes exceed (k^(L+1)-1)/(k-1) = {cap} for k={k}, L={L}; {fix}")
    parent = np.concatenate([[-1], table[:, 0]]).astype(np.int64)
    ids = np.arange(n)
    if np.any(parent[1:] < 0) or np.any(parent[1:] >= ids[1:]):
        bad = int(np.flatnonzero((parent[1:] < 0) | (parent[1:] >= ids[1:]))[0]) + 1
        raise VocabularyError(f"{p}: node {bad} (line {bad + 1}) has parent {parent[bad]}, which does not precede it; {fix}")
    leaf_col = table[:, 1]
    if not np.all(np.isin(leaf_col, (0, 1))):
        raise VocabularyError(f"{p}: the is_leaf column must be 0 or 1; {fix}")
    d = table[:, 2 : 2 + DESCRIPTOR_BYTES]
    if np.any(d < 0) or np.any(d > 255) or np.any(d != np.round(d)):
        raise VocabularyError(f"{p}: descriptor bytes must be integers 0..255; {fix}")
    weight = np.concatenate([[0.0], table[:, -1]])
    if not np.all(np.isfinite(weight)) or np.any(weight < 0):
        raise VocabularyError(f"{p}: weights must be finite and >= 0; {fix}")
    is_leaf = np.concatenate([[False], leaf_col == 1])
    n_children = np.bincount(parent[1:], minlength=n)
    if np.any(n_children > k):
        bad = int(np.argmax(n_children))
        raise VocabularyError(f"{p}: node {bad} has {n_children[bad]} children, more than k={k}; {fix}")
    if np.any(is_leaf & (n_children > 0)):
        raise VocabularyError(f"{p}: a node marked as leaf has children; {fix}")
    if np.any(~is_leaf & (n_children == 0)):
        bad = int(np.flatnonzero(~is_leaf & (n_children == 0))[0])
        raise VocabularyError(f"{p}: inner node {bad} has no children (ORB-SLAM3 would treat it as a word without id); {fix}")
    descriptors = np.concatenate([np.zeros((1, DESCRIPTOR_BYTES)), d]).astype(np.uint8)
    return VocabularyTree(k, L, parent, is_leaf, descriptors, weight, scoring, weighting)


# ----------------------------------------------------------------- building
def build_vocabulary(
    images: Iterable[np.ndarray],
    k: int = 10,
    L: int = 6,
    seed: int = 0,
    out_path: str | Path | None = None,
    features: OrbFeatureConfig = OrbFeatureConfig(),
    max_iter: int = 25,
    max_descriptors: int = 60_000,
) -> Path:
    """Build a DBoW2 text vocabulary from training images; returns the written path.

    ``images``: RGB or grey uint8 frames (a few hundred varied views).
    ``out_path``: where to write the text file (default: a temporary file).
    Gzip the result (``.gz`` suffix in ``out_path``) to ship it.
    """
    config = VocabularyBuildConfig(k=k, L=L, max_iter=max_iter, seed=seed, max_descriptors=max_descriptors)
    sets = [extract_orb_descriptors(im, features) for im in images]
    tree = build_tree(sets, config)
    if out_path is None:
        fd, tmp = tempfile.mkstemp(prefix="splam_orbvoc_", suffix=".txt")
        os.close(fd)
        out_path = tmp
    out = Path(out_path)
    if out.suffix == ".gz":
        plain = out.with_suffix("")
        write_text(tree, plain)
        with open(plain, "rb") as src, gzip.GzipFile(out, "wb", compresslevel=9, mtime=0) as dst:
            shutil.copyfileobj(src, dst)
        plain.unlink()
        return out
    return write_text(tree, out)


# ------------------------------------------------------------------ shipping
def cache_dir() -> Path:
    """``$SPLAM_FILTER_CACHE`` or ``~/.cache/splam_filter``."""
    env = os.environ.get("SPLAM_FILTER_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "splam_filter"


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def shipped_vocabulary_path() -> Path:
    """The shipped vocabulary, decompressed on first use into :func:`cache_dir` and checksum-verified.

    Raises :class:`VocabularyError` (with the rebuild command) if the shipped
    file or its checksum is missing or the decompressed text does not match.
    """
    fix = f"rebuild it with `{REBUILD_COMMAND}` (writes {SHIPPED_VOCABULARY_GZ.name} and its checksum)"
    if not SHIPPED_VOCABULARY_GZ.is_file() or not SHIPPED_VOCABULARY_SHA256.is_file():
        raise VocabularyError(f"the shipped vocabulary {SHIPPED_VOCABULARY_GZ} or its checksum file is missing; {fix}")
    expected = SHIPPED_VOCABULARY_SHA256.read_text().split()[0].strip().lower()
    target = cache_dir() / f"splam_orbvoc-{expected[:16]}.txt"
    if target.is_file() and target.stat().st_size > 0 and _sha256(target) == expected:
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".splam_orbvoc_", dir=target.parent)
    os.close(fd)
    try:
        try:
            with gzip.open(SHIPPED_VOCABULARY_GZ, "rb") as src, open(tmp, "wb") as dst:
                shutil.copyfileobj(src, dst)
        except (OSError, EOFError) as e:
            raise VocabularyError(f"the shipped vocabulary {SHIPPED_VOCABULARY_GZ} is not a valid gzip file ({e}); {fix}") from e
        got = _sha256(Path(tmp))
        if got != expected:
            raise VocabularyError(
                f"the shipped vocabulary decompresses to sha256 {got[:16]}..., expected {expected[:16]}... (corrupt file); {fix}"
            )
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def check_vocabulary_file(path: str | Path) -> Path:
    """Cheap check before handing a file to ORB-SLAM3 (which calls ``exit`` on a bad one).

    Reads the header and the first node lines; raises :class:`VocabularyError`.
    Use :func:`read_text` for the full check.
    """
    p = Path(path)
    fix = f"rebuild it with `{REBUILD_COMMAND}` or pass a valid DBoW2 text vocabulary"
    if not p.is_file():
        raise VocabularyError(f"vocabulary file {p} does not exist; {fix}")
    if p.suffix == ".gz":
        raise VocabularyError(f"{p} is compressed; ORB-SLAM3 needs the plain text file (gunzip it)")
    try:
        with open(p, "r") as f:
            head = f.readline().split()
            first = f.readline().split()
    except (OSError, UnicodeDecodeError) as e:
        raise VocabularyError(f"vocabulary file {p} cannot be read ({e}); {fix}") from e
    if len(head) != 4 or not all(h.isdigit() for h in head):
        raise VocabularyError(f"{p}: line 1 must be 'k L scoring weighting' (e.g. '10 6 0 0'); {fix}")
    if len(first) != 3 + DESCRIPTOR_BYTES:
        raise VocabularyError(f"{p}: node lines need 'parent is_leaf d0..d31 weight'; {fix}")
    return p
