"""The windowed matcher of own SLAM against a brute-force statement of its rule."""

import numpy as np
import pytest

from splam_filter.slam.own_match import hamming, match_in_window

BIG = 10**9


def brute_force(quv, qd, kuv, kd, radius, max_distance, ratio):
    """All query-keypoint distances, then the documented rule, one query at a time."""
    x = np.unpackbits(qd, axis=1).astype(np.int64)
    y = np.unpackbits(kd, axis=1).astype(np.int64)
    H = x @ (1 - y).T + (1 - x) @ y.T
    d2 = ((quv[:, None, :] - kuv[None, :, :]) ** 2).sum(-1)
    H = np.where(d2 <= radius * radius, H, BIG)
    q, k, dd = [], [], []
    for i in range(len(quv)):
        row = H[i]
        if row.min() >= BIG:
            continue
        j = int(np.lexsort((np.arange(len(row)), row))[0])  # least distance, then lowest index
        srt = np.sort(row)
        second = srt[1] if len(srt) > 1 and srt[1] < BIG else np.inf
        if row[j] <= max_distance and row[j] < ratio * second:
            q.append(i), k.append(j), dd.append(row[j])
    q, k, dd = np.array(q, int), np.array(k, int), np.array(dd, int)
    keep = [m[np.lexsort((q[m], dd[m]))[0]] for m in (np.flatnonzero(k == j) for j in np.unique(k))]
    keep = np.sort(np.array(keep, int))
    return q[keep], k[keep], dd[keep]


@pytest.mark.parametrize("trial", range(12))
def test_matches_equal_the_brute_force_rule(trial):
    rng = np.random.default_rng(trial)
    nq, nk = int(rng.integers(1, 200)), int(rng.integers(1, 300))
    kuv = rng.uniform(0, 1, size=(nk, 2)) * [320, 240]
    kd = rng.integers(0, 256, size=(nk, 32), dtype=np.uint8)
    src = rng.integers(0, nk, size=nq)
    quv = kuv[src] + rng.normal(scale=5, size=(nq, 2))
    qd = kd[src] ^ ((rng.random((nq, 32)) < 0.05) * rng.integers(1, 256, size=(nq, 32))).astype(np.uint8)
    if trial % 3 == 0:  # coarse descriptors: many equal distances, so the tie rules matter
        qd &= 0x81
        kd &= 0x81
    radius = float(rng.choice([4.0, 6.0, 15.0, 37.5]))
    got = match_in_window(quv, qd, kuv, kd, radius, 64, 0.9)
    want = brute_force(quv, qd, kuv, kd, radius, 64, 0.9)
    for g, w in zip(got, want):
        assert np.array_equal(g, w)
    assert np.array_equal(got[2], hamming(qd[got[0]], kd[got[1]]))


def test_empty_inputs_and_far_queries_give_no_matches():
    rng = np.random.default_rng(0)
    kuv = rng.uniform(0, 100, size=(50, 2))
    kd = rng.integers(0, 256, size=(50, 32), dtype=np.uint8)
    assert all(len(a) == 0 for a in match_in_window(np.zeros((0, 2)), np.zeros((0, 32), np.uint8), kuv, kd, 10, 64, 0.9))
    assert all(len(a) == 0 for a in match_in_window(kuv, kd, np.zeros((0, 2)), np.zeros((0, 32), np.uint8), 10, 64, 0.9))
    assert all(len(a) == 0 for a in match_in_window(kuv + 500.0, kd, kuv, kd, 10, 64, 0.9))
