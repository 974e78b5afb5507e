"""The trainer and the epsilon-greedy policy, on FakeStepEnv (StepEnv's gymnasium interface, no simulator)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.qtable import PaperReward, QTable, n3d_bin
from splam_filter.learning.actions import ActionSet
from splam_filter.learning.train import (EpsilonGreedyPolicy, ExploitPolicy, TerminalMode, TrainConfig, TrainResult,
                                         Transition, apply_transition, train)
from splam_filter.testing.fake_env import FakeStepEnv


# ------------------------------------------------------------------ config and schedule
def test_schedule_is_algorithm_1():
    cfg = TrainConfig(random_episodes=2, episodes_per_epsilon=3)
    assert cfg.epsilons() == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9])
    sched = cfg.schedule()
    assert sched[:2] == [None, None]
    assert len(sched) == 2 + 9 * 3
    assert sched[2:5] == pytest.approx([0.1] * 3) and sched[-3:] == pytest.approx([0.9] * 3)
    assert TrainConfig(random_episodes=2, episodes_per_epsilon=3, max_episodes=4).schedule() == [None, None, 0.1, 0.1]


@pytest.mark.parametrize("kw", [dict(alpha=0.0), dict(gamma=1.5), dict(epsilon_start=0.5, epsilon_max=0.2),
                                dict(episodes_per_epsilon=0), dict(max_episodes=0), dict(epsilon_step=0.0),
                                dict(random_episodes=-1), dict(alpha=float("nan"))])
def test_config_rejects_bad_values(kw):
    with pytest.raises(ConfigError):
        TrainConfig(**kw)


# ------------------------------------------------------------------ policy
def _obs(rng, n=82, valid=None):
    return {"n3d": rng.uniform(0, 600, n), "valid": np.ones(n, bool) if valid is None else valid}


def test_policy_epsilon_one_is_greedy_and_respects_validity():
    aset = ActionSet()
    rng = np.random.default_rng(0)
    table = QTable(np.random.default_rng(1).normal(size=(20, 2, 20)))
    pol = EpsilonGreedyPolicy(aset, 3, exploit=ExploitPolicy.ARGMAX)
    for _ in range(20):
        valid = rng.random(82) < 0.5
        valid[0] = True
        obs = _obs(rng, valid=valid)
        a = pol.act(obs, table, 1.0)
        q = aset.q_values(table, obs["n3d"])
        assert valid[a] and q[a] == q[valid].max()


def test_filtered_exploitation_is_uniform_over_the_safe_valid_actions_and_greedy_if_none():
    """The paper's training policy: random walks with an action filter derived from the learnt Q values."""
    aset = ActionSet()
    obs = _obs(np.random.default_rng(0))
    v = np.full((20, 2, 20), -20.0)
    v[:, 0, 3] = -5.0  # forward, |dtheta| bin 3: safe at -10 (actions with heading change 4.5 and -4.5 deg)
    v[:, 1, 3] = -9.0  # backward, same bin: safe too
    table = QTable(v)
    pol = EpsilonGreedyPolicy(aset, 1)  # FILTERED_RANDOM with threshold -10 by default
    safe = set(pol.safe_actions(obs, table).tolist())
    j, k = aset.table_indices
    assert safe == set(np.flatnonzero(k == 3).tolist()) and len(safe) == 4
    picks = np.array([pol.act(obs, table, 1.0) for _ in range(2000)])
    assert set(picks.tolist()) == safe
    assert np.all(np.abs(np.bincount(picks, minlength=82)[sorted(safe)] - 500) < 100)  # uniform, not best-Q only
    none_safe = QTable(np.where(v > -10, v - 6.0, v))  # forward bin 3 at -11 is the best, nothing >= -10
    best = set(np.flatnonzero((k == 3) & (j == 0)).tolist())
    assert {pol.act(obs, none_safe, 1.0) for _ in range(100)} == best


def test_policy_epsilon_zero_is_uniform_over_valid():
    aset = ActionSet()
    valid = np.zeros(82, bool)
    valid[[3, 10, 50, 70]] = True
    obs = _obs(np.random.default_rng(0), valid=valid)
    table = QTable.from_reward_prior()
    pol = EpsilonGreedyPolicy(aset, 0)
    picks = np.array([pol.act(obs, table, 0.0) for _ in range(4000)])
    assert set(picks.tolist()) == {3, 10, 50, 70}
    counts = np.bincount(picks, minlength=82)[[3, 10, 50, 70]]
    assert np.all(np.abs(counts - 1000) < 150)


def test_policy_exploitation_fraction_matches_epsilon():
    aset = ActionSet()
    obs = _obs(np.random.default_rng(0))
    table = QTable(np.random.default_rng(1).normal(size=(20, 2, 20)))
    pol = EpsilonGreedyPolicy(aset, 5, exploit=ExploitPolicy.ARGMAX)
    best = pol.greedy(obs, table)
    picks = np.array([pol.act(obs, table, 0.7) for _ in range(4000)])
    # greedy with prob 0.7, plus the random branch hitting it with prob 0.3/82
    assert abs(np.mean(picks == best) - (0.7 + 0.3 / 82)) < 0.03


def test_policy_is_deterministic_for_a_seed_and_rejects_no_valid_action():
    aset = ActionSet()
    obs = _obs(np.random.default_rng(0))
    table = QTable.constant(0.0)  # all ties: broken at random
    a = [EpsilonGreedyPolicy(aset, 9).act(obs, table, 0.5) for _ in range(3)]
    seq1 = [EpsilonGreedyPolicy(aset, 9) for _ in range(2)]
    s1 = [seq1[0].act(obs, table, 0.5) for _ in range(50)]
    s2 = [seq1[1].act(obs, table, 0.5) for _ in range(50)]
    assert len(set(a)) == 1 and s1 == s2 and len(set(s1)) > 5
    with pytest.raises(InvalidInputError):
        EpsilonGreedyPolicy(aset, 0).act({"n3d": obs["n3d"], "valid": np.zeros(82, bool)}, table, 0.5)


# ------------------------------------------------------------------ trainer
@pytest.mark.parametrize("exploit,min_visited,gain", [(ExploitPolicy.FILTERED_RANDOM, 0.8, 1.5),
                                                      (ExploitPolicy.ARGMAX, 0.95, 2.0)])
def test_q_values_move_toward_the_rewards_and_failing_actions_rank_lowest(exploit, min_visited, gain):
    env = FakeStepEnv(fail_from_bin=14, max_steps=20)
    res = train(env, TrainConfig(random_episodes=300, episodes_per_epsilon=20, alpha=0.5, seed=0, exploit=exploit))
    A = res.table.array
    touched = res.table.visits > 0
    assert touched.mean() > min_visited
    assert np.array_equal(touched, A != 0.0)  # the visit counts say which cells were updated
    assert res.table.visits.sum() == sum(e.updates for e in res.episodes)
    safe, fail = A[:, :, :14][touched[:, :, :14]], A[:, :, 14:][touched[:, :, 14:]]
    assert fail.max() < 0 and safe.max() < 0  # every reward is negative
    assert fail.mean() < safe.mean() - 3.0
    # a failing step is terminal: its value approaches its reward (<= -20 + 0.0167 * 600 - 0.1 * 21)
    assert fail.min() < -15.0
    assert res.table.provenance.startswith("learned:") and "FakeStepEnv" in res.table.provenance
    steps = res.steps_until_failure()
    assert np.mean(steps[-40:]) > gain * np.mean(steps[:300])  # learning keeps SLAM alive longer


@pytest.mark.slow
def test_gamma_09_inverts_the_order_with_moderate_overlap_unless_failure_is_absorbing():
    """Why gamma defaults to 0.5 with TERMINAL: all rewards are negative and failing ends the episode.
    An absorbing failure state (the lost future as a penalty) keeps the order at gamma 0.9 too."""
    out = {}
    for g, mode in ((0.9, TerminalMode.TERMINAL), (0.5, TerminalMode.TERMINAL), (0.9, TerminalMode.ABSORBING)):
        env = FakeStepEnv(fail_from_bin=14, max_steps=50, n3d_max=150.0)
        cfg = TrainConfig(random_episodes=2000, episodes_per_epsilon=1, epsilon_start=0.9, alpha=0.5, gamma=g, seed=1,
                          terminal=mode)
        A = train(env, cfg).table.array[:5]  # N3D < 150: the visited bins
        out[g, mode] = (A[:, :, :14].mean(), A[:, :, 14:].mean())
    assert out[0.9, TerminalMode.TERMINAL][0] < out[0.9, TerminalMode.TERMINAL][1]  # safe below failing: wrong
    assert out[0.5, TerminalMode.TERMINAL][0] > out[0.5, TerminalMode.TERMINAL][1] + 2.0
    assert out[0.9, TerminalMode.ABSORBING][0] > out[0.9, TerminalMode.ABSORBING][1] + 2.0


def test_training_is_reproducible_and_records_episodes(tmp_path):
    cfg = TrainConfig(random_episodes=3, episodes_per_epsilon=2, max_episodes=9, seed=4)
    seen = []
    r1 = train(FakeStepEnv(), cfg, on_episode=lambda rec, q: seen.append((rec.index, rec.epsilon)))
    r2 = train(FakeStepEnv(), cfg)
    strip = lambda r: [{**e.__dict__, 'wall_s': 0} for e in r.episodes]
    assert r1.table == r2.table and strip(r1) == strip(r2)
    assert seen == [(0, None), (1, None), (2, None), (3, 0.1), (4, 0.1), (5, 0.2), (6, 0.2), (7, 0.3), (8, 0.3)]
    assert r3_differs(cfg)
    for e in r1.episodes:
        assert e.steps == e.updates >= 1
        assert (e.termination == "slam_failure") == (e.failure_reason == "lost")
        assert e.termination == "slam_failure" or e.truncation == "max_steps"
    p = r1.save(tmp_path / "log.json")
    d = json.loads(p.read_text())
    assert len(d["episodes"]) == 9 and d["config"]["gamma"] == 0.5 and d["provenance"] == r1.table.provenance
    assert QTable.load(r1.table.save(tmp_path / "q.npz")) == r1.table


def r3_differs(cfg):
    other = train(FakeStepEnv(), TrainConfig(**{**cfg.__dict__, "seed": cfg.seed + 1}))
    return other.table != train(FakeStepEnv(), cfg).table


def test_train_starts_from_a_given_table_and_needs_an_action_set():
    prior = QTable.from_reward_prior()
    res = train(FakeStepEnv(), TrainConfig(random_episodes=1, episodes_per_epsilon=1, max_episodes=1), prior)
    changed = res.table.array != prior.array
    assert 1 <= changed.sum() <= 20

    class NoActions(gym.Env):
        pass

    with pytest.raises(TypeError):
        train(NoActions(), TrainConfig(max_episodes=1))


def test_the_update_bootstraps_from_each_next_action_s_own_state_bin():
    """max_a' Q(bin(n3d'[a']), a') over the valid next actions, not the max of one bin's row."""

    class Recording(FakeStepEnv):
        def step(self, action):
            before = self._o
            out = super().step(action)
            self.log.append((before, int(action), out))
            return out

    rng = np.random.default_rng(5)
    start = QTable(rng.uniform(-20.0, -1.0, size=(20, 2, 20)))
    valid = np.zeros(82, dtype=bool)
    valid[::3] = True
    env = Recording(fail_from_bin=99, max_steps=1, valid=valid)  # never fails: one bootstrapped step
    env.log = []
    cfg = TrainConfig(random_episodes=1, episodes_per_epsilon=1, max_episodes=1, alpha=0.5, gamma=0.5, seed=2)
    res = train(env, cfg, start)
    (_, a, (obs2, r, _, _, info)), = env.log
    acts = env.action_set
    q_next = acts.q_values(start, obs2["n3d"])[valid]
    s, (j, k) = info["state_bin"], info["table_index"]
    want = start.array[s, j, k] + 0.5 * (r + 0.5 * q_next.max() - start.array[s, j, k])
    assert res.table.array[s, j, k] == pytest.approx(want)
    policy = EpsilonGreedyPolicy(acts, 0)
    b, v = policy.best(obs2, start)
    assert v == pytest.approx(q_next.max()) and b == n3d_bin(obs2["n3d"][np.flatnonzero(valid)[np.argmax(q_next)]])


# ------------------------------------------------------------------ rounds, workers, resume
def _strip(records):
    return [{**e.__dict__, "wall_s": 0} for e in records]


@pytest.mark.slow
def test_parallel_workers_merge_deterministically_and_equal_the_in_process_run():
    """Same seed and round size -> the same table and log, whatever the number of worker processes."""
    import functools

    cfg = TrainConfig(random_episodes=4, episodes_per_epsilon=2, max_episodes=10, round_episodes=2, seed=11)
    factory = functools.partial(FakeStepEnv, fail_from_bin=12, max_steps=8)
    inproc = train(factory(), cfg)
    two = train(env_factory=factory, config=cfg, workers=2)
    two_again = train(env_factory=factory, config=cfg, workers=2)
    one = train(env_factory=factory, config=cfg, workers=1)
    assert two.table == inproc.table == one.table == two_again.table
    assert _strip(two.episodes) == _strip(inproc.episodes) == _strip(one.episodes)
    assert two.workers == 2 and [e.round for e in two.episodes] == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]
    assert len({e.env_seed for e in two.episodes}) == 10  # every episode its own reset seed


def test_resuming_at_a_round_boundary_continues_the_same_run(tmp_path):
    cfg = TrainConfig(random_episodes=2, episodes_per_epsilon=2, max_episodes=8, round_episodes=2, seed=3)
    full = train(FakeStepEnv(), cfg)
    saved = {}
    train(FakeStepEnv(), TrainConfig(**{**cfg.__dict__, "max_episodes": 4}),
          on_round=lambda recs, q: saved.update(table=q.save(tmp_path / "q.npz")))
    half = QTable.load(saved["table"])
    assert half.metadata["episodes"] == 4
    first = train(FakeStepEnv(), TrainConfig(**{**cfg.__dict__, "max_episodes": 4}))
    rest = train(FakeStepEnv(), cfg, half, start_episode=4, previous=first.episodes)
    assert rest.table == full.table and _strip(rest.episodes) == _strip(full.episodes)
    with pytest.raises(ConfigError, match="multiple of round_episodes"):
        train(FakeStepEnv(), cfg, half, start_episode=3)


def test_train_checks_its_arguments():
    with pytest.raises(ConfigError, match="exactly one"):
        train(None, TrainConfig(max_episodes=1))
    with pytest.raises(ConfigError, match="env_factory"):
        train(FakeStepEnv(), TrainConfig(max_episodes=1), workers=2)
    for kw in (dict(round_episodes=0), dict(terminal=TerminalMode.ABSORBING, gamma=1.0), dict(exploit="argmax"),
               dict(safe_threshold=float("inf"))):
        with pytest.raises(ConfigError):
            TrainConfig(**kw)


def test_progress_bar_and_metadata(capsys):
    res = train(FakeStepEnv(), TrainConfig(random_episodes=2, episodes_per_epsilon=1, max_episodes=4), progress=True)
    err = capsys.readouterr().err
    assert "4/4" in err and "steps_to_failure" in err and "eps=" in err
    m = res.table.metadata
    assert m["episodes"] == 4 and m["gamma"] == 0.5 and m["terminal"] == {"mode": "terminal", "value": 0.0}
    assert m["policy"] == {"exploit": "filtered_random", "safe_threshold": -10.0}
    assert m["schedule"]["random_episodes"] == 2 and m["seed"] == 0 and m["visits_shape"] == [20, 2, 20]


# ------------------------------------------------------------------ the update rule on a tiny hand-made MDP
def test_terminal_and_absorbing_updates_converge_to_their_hand_computed_fixed_points():
    """A two-state chain: from state bin 10 the action (0, 0) is safe and leads to a state whose only valid
    action is (0, 5) in bin 10; the action (0, 5) fails.  Rewards r_safe = -4, r_fail = -12.

    TERMINAL (gamma = 0.5): Q_fail = -12; Q_safe = -4 + 0.5 * max(Q_safe, Q_fail) -> -8 (> -12: safe ranks higher).
    gamma = 0.9: Q_safe = -4 + 0.9 * max(Q_safe, -12) -> -4 + 0.9 * -12 = -14.8 < Q_fail = -12: failing ranks ABOVE
    safe, and the bootstrap even prefers the failing action (why gamma = 0.9 is wrong with TERMINAL).
    ABSORBING (gamma = 0.9, c = -23): Q_fail = -12 + 0.9 * -230 = -219; Q_safe = -40 > Q_fail: the order is right.
    """
    aset = ActionSet()
    j, k = aset.table_indices
    a_safe = int(np.flatnonzero((j == 0) & (k == 0))[0])
    a_fail = int(np.flatnonzero((j == 0) & (k == 5))[0])
    n3d = np.full(82, 310.0)  # bin 10 for every action
    both = np.zeros(82, bool)
    both[[a_safe, a_fail]] = True
    safe_t = Transition(310.0, 0, 0, -4.0, False, next_n3d=n3d, next_valid=both)
    fail_t = Transition(310.0, 0, 5, -12.0, True)
    for gamma, mode, want_safe, want_fail in ((0.5, TerminalMode.TERMINAL, -8.0, -12.0),
                                              (0.9, TerminalMode.TERMINAL, -14.8, -12.0),
                                              (0.9, TerminalMode.ABSORBING, -40.0, -12.0 + 0.9 * -230.0)):
        cfg = TrainConfig(gamma=gamma, terminal=mode, alpha=0.5)
        q = QTable.constant(0.0)
        for _ in range(400):
            for t in (safe_t, fail_t):
                q, up = apply_transition(q, t, aset, alpha=cfg.alpha, gamma=cfg.gamma, terminal_value=cfg.terminal_value())
                assert up
        assert q.array[10, 0, 0] == pytest.approx(want_safe, abs=1e-6)
        assert q.array[10, 0, 5] == pytest.approx(want_fail, abs=1e-6)
        assert q.visits[10, 0, 0] == q.visits[10, 0, 5] == 400 and q.visits.sum() == 800
    # a collision and a non-failing step without a logged next state are not learned from
    q0 = QTable.constant(0.0)
    for t in (Transition(310.0, 0, 0, -4.0, False, collision=True), Transition(310.0, 0, 0, -4.0, False)):
        q1, up = apply_transition(q0, t, aset, alpha=0.5, gamma=0.5)
        assert not up and q1 is q0


class _ExplodingEnv(FakeStepEnv):
    def reset(self, *, seed=None, options=None):
        from splam_filter.core.errors import SimulationError

        raise SimulationError("SLAM did not initialise (fake)")


@pytest.mark.slow
def test_a_worker_s_error_reaches_the_caller_typed():
    from splam_filter.core.errors import SimulationError

    with pytest.raises(SimulationError, match="did not initialise"):
        train(env_factory=_ExplodingEnv, config=TrainConfig(max_episodes=2), workers=2)


def test_an_episode_that_starts_with_no_valid_action_is_empty_not_a_crash():
    """A start boxed in on every side (no collision-free arc): the episode ends at once, truncated, nothing learned
    (a long training run died on this at its 87th episode before)."""
    from splam_filter.learning.train import run_episode

    env = FakeStepEnv(valid=np.zeros(ActionSet().n_actions, dtype=bool))
    out = run_episode(env, QTable.from_reward_prior(), TrainConfig(), 0, 0.5)
    assert out.record.steps == 0 and out.record.truncation == "no_valid_action" and out.record.termination is None
    assert out.transitions == () and env.actions_taken == []
