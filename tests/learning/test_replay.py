"""Replaying logged episodes (learning/replay.py): a deterministic env reproduces its log, and a scorer's score
of each logged action is the one it gives at that state."""

import numpy as np
import pytest

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.scorers import N3DScorer
from splam_filter.learning.offline import episodes, record_random_walks
from splam_filter.learning.replay import replay_agreement, replay_episode
from splam_filter.testing.fake_env import FakeStepEnv


def test_a_deterministic_env_replays_its_log_exactly():
    env = FakeStepEnv(fail_from_bin=12, max_steps=8)
    recs = list(record_random_walks(env, 6, seed=3, map="fake", backend="none"))
    for key, steps in episodes(recs).items():
        rep = replay_episode(env, steps, N3DScorer())
        agree = replay_agreement(rep, len(steps))
        assert agree["steps_replayed"] == len(steps) == agree["steps_logged"]
        assert agree["labels_differ"] == 0 and agree["n3d_differ"] == 0 and agree["max_n3d_abs_diff"] == 0.0
        assert [s.action for s in rep] == [r.action for r in steps]
        # N3DScorer scores a step by its N3D (a StepBatch holds whole points): the logged action's rounded N3D
        assert [s.score for s in rep] == [float(np.round(r.n3d)) for r in steps]
        assert [s.failed for s in rep] == [r.failed for r in steps]


def test_a_replay_that_diverges_is_counted_not_hidden():
    env = FakeStepEnv(fail_from_bin=12, max_steps=8)
    steps = episodes(list(record_random_walks(env, 1, seed=3, map="fake", backend="none")))
    steps = next(iter(steps.values()))
    other = FakeStepEnv(fail_from_bin=30, max_steps=8)  # never fails: every logged failure differs
    rep = replay_episode(other, steps, N3DScorer())
    agree = replay_agreement(rep, len(steps))
    assert agree["failures_replayed"] == 0 and agree["labels_differ"] == agree["failures_logged"]


def test_bad_inputs_are_refused():
    env = FakeStepEnv()
    recs = list(record_random_walks(env, 2, seed=1, map="fake", backend="none"))
    eps = list(episodes(recs).values())
    with pytest.raises(InvalidInputError, match="one episode"):
        replay_episode(env, eps[0] + eps[1], N3DScorer())
    if len(eps[0]) > 1:
        with pytest.raises(InvalidInputError, match="without gaps"):
            replay_episode(env, eps[0][1:], N3DScorer())
    with pytest.raises(TypeError):
        replay_episode(env, eps[0], object())
    assert replay_episode(env, [], N3DScorer()) == []
    assert np.isfinite(replay_agreement([])["max_n3d_abs_diff"])
