"""Steps till SLAM failure with each scorer filtering a random walk (on FakeStepEnv)."""

import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, ScorerError
from splam_filter.core.features import N3DConfig
from splam_filter.core.qtable import SHAPE, QTable
from splam_filter.core.scorers import N3DScorer, NaiveScorer, NbvScorer, QTableScorer
from splam_filter.core.types import Pose2D
from splam_filter.learning.actions import ActionSet
from splam_filter.learning.evaluation import action_batch, compare_scorers, filtered_random_walk
from splam_filter.testing.fake_env import FakeStepEnv
from splam_filter.testing.fakes import FakeNaNScorer


def test_action_batch_carries_every_action_s_features():
    aset = ActionSet()
    n3d = np.arange(82.0)
    b = action_batch(aset, Pose2D(1.0, 2.0, 0.5), n3d)
    f = b
    assert len(b) == 82 and np.array_equal(f.n3d, np.arange(82)) and np.array_equal(f.direction, aset.signs)
    np.testing.assert_allclose(f.heading_change_rad, np.abs(aset.dthetas_rad))
    np.testing.assert_allclose(f.end_poses, aset.end_poses(Pose2D(1.0, 2.0, 0.5)))
    tr = b.trajectories[5]
    np.testing.assert_allclose(tr.poses[-1], f.end_poses[5], atol=1e-9)
    assert b.n3d_config is None and action_batch(aset, Pose2D(0, 0, 0), n3d, n3d_config=N3DConfig()).n3d_config == N3DConfig()
    with pytest.raises(ConfigError):
        action_batch(aset, Pose2D(0, 0, 0), np.zeros(3))


@pytest.mark.parametrize("n3d_max", [600.0, 300.0, 7.0])
def test_the_scorer_and_the_learner_bin_identically_at_the_edges(n3d_max):
    """The filter's QTableScorer and the learner (ActionSet.q_values: greedy actions and bootstraps; the
    transitions' table indices in apply_transition / offline replay) look up the same cell for every action,
    with N3D at, just below and just above every bin edge."""
    from splam_filter.learning.train import Transition, apply_transition

    aset = ActionSet()
    i, j, k = np.meshgrid(np.arange(20), np.arange(2), np.arange(20), indexing="ij")
    t = QTable(i * 10000.0 + j * 100.0 + k, n3d_max=n3d_max)  # each value names its cell
    w = n3d_max / 20
    rng = np.random.default_rng(int(n3d_max))
    edges = np.round(np.arange(21) * w)
    for rep in range(12):
        n3d = rng.choice(np.concatenate([edges, edges - 1, edges + 1, [0, 10 * n3d_max]]), aset.n_actions).clip(0)
        b = action_batch(aset, Pose2D(0.0, 0.0, 0.0), n3d)
        scored = QTableScorer(t, beyond_range_score=None).score(b, None)
        np.testing.assert_array_equal(scored, aset.q_values(t, b.n3d))
        for a in rng.choice(aset.n_actions, 5):  # the cell a transition of action a updates
            jj, kk = aset.table_index(int(a))
            tr = Transition(n3d=float(b.n3d[a]), direction_index=jj, dtheta_bin=kk, reward=-1.0, failed=True)
            t2, _ = apply_transition(t, tr, aset, alpha=1.0, gamma=0.0)
            v = int(scored[a])
            assert [tuple(c) for c in np.argwhere(t2.array != t.array)] == [(v // 10000, v // 100 % 100, v % 100)]


def test_a_scorer_that_knows_the_failure_rule_walks_longer_than_naive_from_the_same_starts():
    # the fake fails every step with |dtheta| bin >= 12; a table that scores those bins low knows the rule
    v = np.zeros(SHAPE)
    v[:, :, 12:] = -20.0
    knows = QTableScorer(QTable(v))
    env = FakeStepEnv(fail_from_bin=12, max_steps=15)
    res = compare_scorers(env, {"q": (knows, -10.0), "naive": (NaiveScorer(), 0.0), "n3d": (N3DScorer(), 100.0),
                                "nbv": (NbvScorer(), 0.0)}, episodes=10, seed=3)
    assert res["q"]["steps_mean"] == 15 and res["q"]["slam_failures"] == 0  # never fails: every episode capped
    assert res["naive"]["steps_mean"] < 5 and res["naive"]["slam_failures"] >= 8
    assert res["n3d"]["slam_failures"] >= 5  # N3D carries no signal in this fake
    seeds = {k: [e["env_seed"] for e in r["per_episode"]] for k, r in res.items()}
    assert seeds["q"] == seeds["naive"] == seeds["n3d"]  # the same starts for every scorer
    assert res["naive"]["distance_m"] == pytest.approx(sum(e["steps"] for e in res["naive"]["per_episode"]))
    again = filtered_random_walk(env, NaiveScorer(), 0.0, episodes=10, seed=3).summary()
    assert again["per_episode"] == res["naive"]["per_episode"]  # seeded
    # a threshold nothing passes: the best-scoring valid action each step, counted
    strict = filtered_random_walk(env, knows, 1.0, episodes=2, seed=0).summary()
    assert strict["no_safe_steps"] == sum(e["steps"] for e in strict["per_episode"])
    with pytest.raises(ScorerError):
        filtered_random_walk(env, FakeNaNScorer(), 0.0, episodes=1)


def test_an_episode_range_equals_the_same_episodes_of_a_longer_run():
    """start_episode: a run can be split per episode and resumed (scripts/steps_till_failure.py)."""
    env = FakeStepEnv(fail_from_bin=12, max_steps=8)
    whole = filtered_random_walk(env, NaiveScorer(), 0.0, episodes=3, seed=5).summary()["per_episode"]
    parts = [filtered_random_walk(env, NaiveScorer(), 0.0, episodes=1, seed=5, start_episode=i).summary()["per_episode"][0]
             for i in range(3)]
    assert parts == whole
