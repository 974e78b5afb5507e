"""Descriptor matching for :mod:`splam_filter.slam.own` (numpy + OpenCV).

* :func:`hamming` — Hamming distances of paired 32-byte ORB descriptors.
* :func:`match_in_window` — guided matching: each query (a projected map point,
  or a reference keypoint's last position) is matched to the frame keypoints
  within ``radius_px`` of it, by descriptor distance with a ratio test and a
  one-to-one constraint.  Fully vectorised through a uniform grid of cells.
* :func:`match_brute_force` — k-NN brute force with a ratio test (OpenCV).
"""

from __future__ import annotations

import numpy as np


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamming distance of (N, 32) uint8 descriptor arrays, (N,) int."""
    x = np.bitwise_xor(np.ascontiguousarray(a).view(np.uint64), np.ascontiguousarray(b).view(np.uint64))
    return np.bitwise_count(x).sum(axis=1).astype(np.int32)


def _best_per_group(group: np.ndarray, dist: np.ndarray, n_groups: int):
    """For pairs labelled by ``group``: index of the best pair per group and the second-best distance."""
    order = np.argsort(group.astype(np.int64) * 1024 + dist, kind="stable")
    g = group[order]
    first = np.ones(g.size, dtype=bool)
    first[1:] = g[1:] != g[:-1]
    best = order[first]
    # second best: the element after each first, if it is in the same group
    pos = np.flatnonzero(first)
    nxt = pos + 1
    has2 = nxt < g.size
    has2[has2] = g[nxt[has2]] == g[pos[has2]]
    second = np.full(best.size, np.iinfo(np.int32).max, dtype=np.int64)
    second[has2] = dist[order[nxt[has2]]]
    return best, second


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

    Returns ``(query_idx, kp_idx, distance)``; each keypoint is used at most
    once (its best query wins) and each query at most once.
    """
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int32))
    if len(query_uv) == 0 or len(kp_uv) == 0:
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
    starts = np.cumsum(counts) - counts
    qi_all, ki_all = [], []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            cx, cy = qc[:, 0] + dx, qc[:, 1] + dy
            ok = (cx >= 0) & (cx < gw) & (cy >= 0) & (cy < gh)
            q = np.flatnonzero(ok)
            cid = cy[q] * gw + cx[q]
            n = counts[cid]
            tot = int(n.sum())
            if tot == 0:
                continue
            qrep = np.repeat(q, n)
            offs = np.arange(tot) - np.repeat(np.cumsum(n) - n, n)
            qi_all.append(qrep)
            ki_all.append(order[np.repeat(starts[cid], n) + offs])
    if not qi_all:
        return empty
    qi = np.concatenate(qi_all)
    ki = np.concatenate(ki_all)
    d2 = ((query_uv[qi] - kp_uv[ki]) ** 2).sum(axis=1)
    keep = d2 <= radius_px * radius_px
    qi, ki = qi[keep], ki[keep]
    if qi.size == 0:
        return empty
    dist = hamming(query_desc[qi], kp_desc[ki])
    best, second = _best_per_group(qi, dist, len(query_uv))
    bd = dist[best]
    ok = (bd <= max_distance) & (bd < ratio * second)
    best = best[ok]
    if best.size == 0:
        return empty
    qi, ki, dist = qi[best], ki[best], dist[best]
    # one-to-one: the best query per keypoint
    order = np.argsort(ki.astype(np.int64) * 1024 + dist, kind="stable")
    first = np.ones(order.size, dtype=bool)
    first[1:] = ki[order][1:] != ki[order][:-1]
    sel = np.sort(order[first])
    return qi[sel], ki[sel], dist[sel]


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
