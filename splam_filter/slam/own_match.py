"""Descriptor matching for :mod:`splam_filter.slam.own` (numpy + OpenCV).

* :func:`hamming` — Hamming distances of paired 32-byte ORB descriptors.
* :func:`match_in_window` — guided matching: each query (a projected map point,
  or a reference keypoint's last position) is matched to the frame keypoints
  within ``radius_px`` of it, by descriptor distance with a ratio test and a
  one-to-one constraint.  Fully vectorised through a uniform grid of cells;
  ties are broken by index, so the result does not depend on the grid.
* :func:`match_brute_force` — k-NN brute force with a ratio test (OpenCV).
"""

from __future__ import annotations

import numpy as np


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamming distance of (N, 32) uint8 descriptor arrays, (N,) int."""
    return _hamming64(_as_u64(a), _as_u64(b)).astype(np.int32)


def _as_u64(desc: np.ndarray) -> np.ndarray:
    """(N, 32) uint8 descriptors as (N, 4) uint64 words (a view when contiguous)."""
    return np.ascontiguousarray(desc).view(np.uint64)


def _hamming64(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) int64 Hamming distances of (N, 4) uint64 rows (word-major layout: ~5x faster than row-wise)."""
    x = np.bitwise_xor(a, b).T.copy()
    c = np.bitwise_count(x)
    return c[0].astype(np.int64) + c[1] + c[2] + c[3]


def match_in_window(
    query_uv: np.ndarray,
    query_desc: np.ndarray,
    kp_uv: np.ndarray,
    kp_desc: np.ndarray,
    radius_px: float,
    max_distance: int,
    ratio: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Match queries to keypoints within a window.

    Each query's candidates are the keypoints within ``radius_px``; its match is
    the candidate of least Hamming distance (ties: the lowest keypoint index),
    kept if that distance is at most ``max_distance`` and below ``ratio`` times
    the second-least.  Then each keypoint keeps its best query (ties: the lowest
    query index).  Returns ``(query_idx, kp_idx, distance)`` sorted by query.

    Candidates come from a uniform grid of ``radius_px`` cells: the keypoints,
    sorted by cell, make each query's three rows of three cells three contiguous
    runs, so all candidate pairs are enumerated in query order by one
    vectorised expansion, and the per-query minimum is a segment reduction
    (no sort).
    """
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int32))
    nq, nk = len(query_uv), len(kp_uv)
    if nq == 0 or nk == 0:
        return empty
    cell = max(float(radius_px), 1.0)
    kc = np.floor(kp_uv / cell).astype(np.int64)
    qc = np.floor(query_uv / cell).astype(np.int64)
    lo = np.minimum(kc.min(axis=0), qc.min(axis=0)) - 1
    kc -= lo
    qc -= lo
    gw = int(max(kc[:, 0].max(), qc[:, 0].max())) + 2
    gh = int(max(kc[:, 1].max(), qc[:, 1].max())) + 2
    kid = kc[:, 1] * gw + kc[:, 0]
    order = np.argsort(kid, kind="stable")
    counts = np.bincount(kid, minlength=gw * gh)
    ends = np.cumsum(counts)
    starts = ends - counts
    # rows cy-1, cy, cy+1 of each query; cells cx-1..cx+1 of a row are contiguous in `order`
    # (the grid has a free border, so cx-1 >= 0, cx+1 < gw and cy+-1 stay inside)
    row0 = (qc[:, 1:2] + np.array([-1, 0, 1])) * gw + qc[:, 0:1]  # (nq, 3) cell ids of the row centres
    run_s = starts[row0 - 1].ravel()
    run_e = ends[row0 + 1].ravel()
    lens = run_e - run_s
    tot = int(lens.sum())
    if tot == 0:
        return empty
    csum = np.cumsum(lens)
    pos = np.arange(tot) + np.repeat(run_s - (csum - lens), lens)
    ki = order[pos]
    qi = np.repeat(np.repeat(np.arange(nq), 3), lens)
    qu, qv = np.ascontiguousarray(query_uv[:, 0]), np.ascontiguousarray(query_uv[:, 1])
    ku, kv = np.ascontiguousarray(kp_uv[:, 0]), np.ascontiguousarray(kp_uv[:, 1])
    du = qu[qi] - ku[ki]
    dv = qv[qi] - kv[ki]
    keep = du * du + dv * dv <= radius_px * radius_px
    qi, ki = qi[keep], ki[keep]
    if qi.size == 0:
        return empty
    dist = _hamming64(np.take(_as_u64(query_desc), qi, axis=0), np.take(_as_u64(kp_desc), ki, axis=0))
    # per query (qi is sorted): least (distance, keypoint) and the second-least distance
    key = dist * nk + ki
    seg = np.flatnonzero(np.r_[True, qi[1:] != qi[:-1]])
    best_key = np.minimum.reduceat(key, seg)
    seg_len = np.diff(np.r_[seg, qi.size])
    big = np.iinfo(np.int64).max
    key2 = np.where(key == np.repeat(best_key, seg_len), big, key)
    second_key = np.minimum.reduceat(key2, seg)
    bd = best_key // nk
    second = np.where(second_key == big, big, second_key // nk)
    ok = (bd <= max_distance) & (bd < ratio * second)
    if not ok.any():
        return empty
    q, k, dd = qi[seg[ok]], best_key[ok] % nk, bd[ok]
    # one-to-one: the best query per keypoint
    o = np.lexsort((q, dd, k))
    first = np.r_[True, k[o][1:] != k[o][:-1]]
    sel = np.sort(o[first])
    return q[sel], k[sel], dd[sel].astype(np.int32)


def match_brute_force(
    desc_a: np.ndarray, desc_b: np.ndarray, max_distance: int, ratio: float
) -> tuple[np.ndarray, np.ndarray]:
    """k-NN (k=2) brute-force Hamming matching with a ratio test and one-to-one filtering.

    Returns ``(idx_a, idx_b)``.
    """
    import cv2

    if len(desc_a) < 2 or len(desc_b) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    knn = bf.knnMatch(desc_a, desc_b, k=2)
    ia, ib, dd = [], [], []
    for m in knn:
        if len(m) < 2:
            continue
        a, b = m[0], m[1]
        if a.distance <= max_distance and a.distance < ratio * b.distance:
            ia.append(a.queryIdx)
            ib.append(a.trainIdx)
            dd.append(a.distance)
    if not ia:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ia, ib, dd = np.asarray(ia), np.asarray(ib), np.asarray(dd)
    order = np.lexsort((dd, ib))
    first = np.ones(order.size, dtype=bool)
    first[1:] = ib[order][1:] != ib[order][:-1]
    sel = np.sort(order[first])
    return ia[sel].astype(np.int64), ib[sel].astype(np.int64)
