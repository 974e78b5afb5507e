"""The transitions JSONL schema, splits by episode, and offline Q-learning through the online update rule."""

import json
import math

import numpy as np
import pytest

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.qtable import PaperReward, QTable
from splam_filter.learning.actions import ActionSet
from splam_filter.learning.offline import (
    StepRecord,
    calibrate_table,
    episodes,
    offline_q_learning,
    read_transitions,
    record_random_walks,
    split_episodes,
    transitions,
    write_transitions,
)
from splam_filter.learning.train import TerminalMode, apply_transition
from splam_filter.testing.fake_env import FakeStepEnv

A = ActionSet()


def _line(**kw):
    base = {"episode": 0, "seed": 5, "step": 1, "direction": 1, "heading_change_rad": 0.0, "n3d": 310.0,
            "failed": False, "actions_n3d": [310.0] * 82}
    base.update(kw)
    return base


def test_random_walks_are_logged_in_the_schema_and_read_back(tmp_path):
    recs = list(record_random_walks(FakeStepEnv(fail_from_bin=10, max_steps=5), 6, seed=2, map="fake", backend="none"))
    p = write_transitions(recs, tmp_path / "t.jsonl")
    back = read_transitions(p, n_actions=82)
    assert len(back) == len(recs) > 6
    first = json.loads(p.read_text().splitlines()[0])
    assert {"episode", "seed", "step", "direction", "heading_change_rad", "n3d", "failed", "actions_n3d"} <= set(first)
    for r, b in zip(recs, back):
        assert r.to_json() == b.to_json()
        assert r.n3d == r.actions_n3d[r.action] and r.actions_valid.all()
        assert r.failed == (A.table_index(r.action)[1] >= 10)  # the fake's rule
    eps = episodes(back)
    assert len(eps) == 6 and all([s.step for s in e] == list(range(1, len(e) + 1)) for e in eps.values())
    # every episode ends with a failure or at the cap of 5 steps
    assert all(e[-1].failed or len(e) == 5 for e in eps.values())
    again = list(record_random_walks(FakeStepEnv(fail_from_bin=10, max_steps=5), 6, seed=2, map="fake", backend="none"))
    assert [r.to_json() for r in again] == [r.to_json() for r in recs]  # seeded


@pytest.mark.parametrize("bad,match", [
    (lambda d: d.pop("failed"), "missing field"),
    (lambda d: d.update(direction=0), "direction"),
    (lambda d: d.update(n3d=-1.0), "n3d"),
    (lambda d: d.update(actions_n3d=[1.0] * 3), "one per action"),
    (lambda d: d.update(failed="yes"), "failed"),
    (lambda d: d.update(step=0), "1-based"),
    (lambda d: d.update(colour="red"), "unknown field"),
])
def test_malformed_lines_are_typed_errors_naming_the_line(tmp_path, bad, match):
    d = _line()
    bad(d)
    p = tmp_path / "bad.jsonl"
    p.write_text(json.dumps(_line(step=2)) + "\n" + json.dumps(d) + "\n")
    with pytest.raises(InvalidInputError, match=match) as e:
        read_transitions(p, n_actions=82)
    assert "bad.jsonl:2" in str(e.value)
    p.write_text("{not json\n")
    with pytest.raises(InvalidInputError, match="not JSON"):
        read_transitions(p)
    with pytest.raises(InvalidInputError, match="no such"):
        read_transitions(tmp_path / "missing.jsonl")


def test_split_is_by_episode_never_by_row():
    recs = list(record_random_walks(FakeStepEnv(fail_from_bin=14, max_steps=4), 20, seed=0))
    parts = split_episodes(recs, (0.5, 0.25, 0.25), seed=1)
    keys = [{r.episode_key for r in p} for p in parts]
    assert [len(k) for k in keys] == [10, 5, 5]
    assert not (keys[0] & keys[1] or keys[0] & keys[2] or keys[1] & keys[2])
    assert sum(len(p) for p in parts) == len(recs)
    assert split_episodes(recs, (0.5, 0.25, 0.25), seed=1)[0][0].to_json() == parts[0][0].to_json()


def test_offline_replay_applies_the_online_update_in_episode_order():
    recs = list(record_random_walks(FakeStepEnv(fail_from_bin=12, max_steps=6), 30, seed=3))
    res = offline_q_learning(recs, alpha=0.3, gamma=0.5, passes=2)
    q = QTable.constant(0.0)
    ts = transitions(recs)
    for _ in range(2):
        for t in ts:
            q, _ = apply_transition(q, t, A, alpha=0.3, gamma=0.5)
    assert res.table == q and res.passes == 2
    n_trunc = sum(1 for e in episodes(recs).values() if not e[-1].failed)  # last step of a capped episode
    assert res.skipped == n_trunc and res.updates == 2 * (len(recs) - n_trunc)
    assert res.table.metadata["gamma"] == 0.5 and res.table.provenance.startswith("learned offline")
    # rewards are Eq. 2 of the logged features
    r0 = next(iter(episodes(recs).values()))[0]  # episodes in key order (map, backend, seed, episode)
    assert ts[0].reward == pytest.approx(PaperReward().reward(r0.n3d, math.degrees(r0.heading_change_rad), r0.failed))
    assert offline_q_learning(recs, alpha=0.3, gamma=0.5, passes=2).table == res.table  # deterministic


def test_offline_converges_on_a_hand_made_log_to_the_known_values():
    """Episodes of two steps: straight (safe, N3D 310 -> bin 10, reward -4.823) then a 7.5 deg turn that fails.
    TERMINAL, gamma 0.5: Q(10, fwd, bin 5) = r_fail; Q(10, fwd, bin 0) = r_safe + 0.5 * max over the next
    state's valid actions = r_safe + 0.5 * Q(10, fwd, bin 5) (only that action is valid there)."""
    r = PaperReward()
    r_safe, r_fail = r.reward(310.0, 0.0, False), r.reward(310.0, 7.5, True)
    valid = np.zeros(82, bool)
    j, k = A.table_indices
    a_turn = int(np.flatnonzero((j == 0) & (k == 5))[0])
    valid[a_turn] = True
    lines = []
    for ep in range(3):
        lines.append(StepRecord(ep, 9, 1, 1, 0.0, 310.0, False, np.full(82, 310.0)))
        lines.append(StepRecord(ep, 9, 2, 1, math.radians(7.5), 310.0, True, np.full(82, 310.0), valid))
    res = offline_q_learning(lines, alpha=0.5, gamma=0.5, passes=60)
    assert res.table.array[10, 0, 5] == pytest.approx(r_fail, abs=1e-9)
    assert res.table.array[10, 0, 0] == pytest.approx(r_safe + 0.5 * r_fail, abs=1e-9)
    assert res.table.visits[10, 0, 0] == res.table.visits[10, 0, 5] == 180 and res.skipped == 0
    ab = offline_q_learning(lines, alpha=0.5, gamma=0.5, passes=60, terminal=TerminalMode.ABSORBING)
    assert ab.table.array[10, 0, 5] == pytest.approx(r_fail + 0.5 * -23.0 / 0.5, abs=1e-9)


def test_calibrate_table_records_the_backend_threshold():
    recs = list(record_random_walks(FakeStepEnv(fail_from_bin=12, max_steps=6), 40, seed=4, backend="own"))
    train_p, calib_p = split_episodes(recs, (0.5, 0.5), seed=0)
    table = offline_q_learning(train_p, passes=30).table
    calibrated, choice = calibrate_table(table, calib_p, "own")
    assert calibrated.threshold("own") == choice.threshold and choice.feasible
    assert choice.confusion.n_safe + choice.confusion.n_unsafe == len(calib_p)
    assert choice.confusion.safe_acceptance >= 0.8  # the default rule's floor
    with pytest.raises(InvalidInputError):
        calibrate_table(table, [], "own")
