"""Logged random-walk transitions (JSONL) and offline Q-learning from them.

The transitions file: one JSON object per line, one line per EXECUTED step.
Fields (exact names; ``A`` = the number of actions, 82 for the default
:class:`~splam_filter.learning.actions.ActionSet`, in its index order):

required
    ``episode`` (int: episode id, unique within ``(map, backend, seed)``),
    ``seed`` (int: the episode's reset seed), ``step`` (int, 1-based within the
    episode), ``direction`` (+1 forward / -1 backward), ``heading_change_rad``
    (float: the step's heading change; its absolute value is used),
    ``n3d`` (float >= 0: the executed action's PREDICTED N3D, before the
    step), ``failed`` (bool: SLAM failed during this step -- the label),
    ``actions_n3d`` (list of A floats: every action's predicted N3D at the
    state the step was taken from)
optional
    ``actions_valid`` (list of A bools; default all valid), ``action`` (int),
    ``collision`` (bool, default false: not learned from), ``map``,
    ``backend``, ``camera_profile`` (str; default ""), ``reason`` (str: the
    failure reason), ``next_actions_n3d`` / ``next_actions_valid`` (the next
    state; default: the ``actions_n3d`` / ``actions_valid`` of the line with
    ``step + 1`` of the same episode).

An episode is identified by ``(map, backend, seed, episode)``
(:attr:`StepRecord.episode_key`).  Splits for evaluation are by episode,
never by row (:func:`split_episodes`).

Offline Q-learning (:func:`offline_q_learning`): Q-learning is off-policy,
and the paper's first phase is random motions "to learn an initial set of Q
values", so logged random walks can be replayed through the same update as
online training (:func:`~splam_filter.learning.train.apply_transition`):
``s = bin(n3d)``, ``a = (eta, bin(|dtheta|))``, ``r`` = Eq. 2 recomputed
from the logged features (:class:`~splam_filter.core.qtable.PaperReward`),
``s'`` = the next state's per-action N3D bins (the bootstrap is the max over
its valid actions), terminal on failure.  A step that did not fail and has no
next state logged (the last step of a truncated episode) cannot be
bootstrapped and is skipped (counted).  Episodes in sorted key order, steps in
order, ``passes`` times: deterministic.

Imports numpy only.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.qtable import N3D_MAX, PaperReward, QTable, direction_index, dtheta_bin
from splam_filter.learning.actions import ActionSet
from splam_filter.learning.train import TerminalMode, Transition

REQUIRED_FIELDS = ("episode", "seed", "step", "direction", "heading_change_rad", "n3d", "failed", "actions_n3d")
OPTIONAL_FIELDS = ("actions_valid", "action", "collision", "map", "backend", "camera_profile", "reason",
                   "next_actions_n3d", "next_actions_valid")


@dataclass(frozen=True, eq=False)
class StepRecord:
    """One logged step (module docstring for the fields)."""

    episode: int
    seed: int
    step: int
    direction: int
    heading_change_rad: float
    n3d: float
    failed: bool
    actions_n3d: np.ndarray
    actions_valid: np.ndarray | None = None
    action: int | None = None
    collision: bool = False
    map: str = ""
    backend: str = ""
    camera_profile: str = ""
    reason: str = ""
    next_actions_n3d: np.ndarray | None = None
    next_actions_valid: np.ndarray | None = None

    @property
    def episode_key(self) -> tuple[str, str, int, int]:
        return (self.map, self.backend, self.seed, self.episode)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"episode": self.episode, "seed": self.seed, "step": self.step,
                               "direction": self.direction, "heading_change_rad": self.heading_change_rad,
                               "n3d": self.n3d, "failed": self.failed, "actions_n3d": self.actions_n3d.tolist()}
        for name in OPTIONAL_FIELDS:
            v = getattr(self, name)
            if v is None:
                continue
            out[name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


def _bad(where: str, msg: str) -> InvalidInputError:
    return InvalidInputError(f"{where}: {msg} (the transitions schema: splam_filter.learning.offline)")


def parse_record(d: Any, where: str = "record", n_actions: int | None = None) -> StepRecord:
    """A :class:`StepRecord` from one decoded JSON object, every field checked."""
    if not isinstance(d, dict):
        raise _bad(where, f"a line must be a JSON object, got {type(d).__name__}")
    missing = [f for f in REQUIRED_FIELDS if f not in d]
    if missing:
        raise _bad(where, f"missing field(s) {missing}")
    unknown = sorted(set(d) - set(REQUIRED_FIELDS) - set(OPTIONAL_FIELDS))
    if unknown:
        raise _bad(where, f"unknown field(s) {unknown}")

    def integer(name: str) -> int:
        v = d[name]
        if isinstance(v, bool) or not isinstance(v, int):
            raise _bad(where, f"'{name}' must be an integer, got {v!r}")
        return v

    def number(name: str, lo: float | None = None) -> float:
        v = d[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (lo is not None and v < lo):
            raise _bad(where, f"'{name}' must be a finite number{'' if lo is None else f' >= {lo}'}, got {v!r}")
        return float(v)

    def flag(name: str, default: bool = False) -> bool:
        v = d.get(name, default)
        if not isinstance(v, bool):
            raise _bad(where, f"'{name}' must be true or false, got {v!r}")
        return v

    def vec(name: str, dtype) -> np.ndarray | None:
        if name not in d or d[name] is None:
            return None
        v = d[name]
        if not isinstance(v, list) or (n_actions is not None and len(v) != n_actions):
            raise _bad(where, f"'{name}' must be a list of {n_actions or 'A'} values (one per action)")
        if dtype is bool:
            if not all(isinstance(x, bool) for x in v):
                raise _bad(where, f"'{name}' must hold booleans")
            return np.array(v, dtype=bool)
        a = np.array(v, dtype=float)
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            raise _bad(where, f"'{name}' must hold finite numbers >= 0")
        return a

    step = integer("step")
    if step < 1:
        raise _bad(where, f"'step' is 1-based, got {step}")
    direction = integer("direction")
    if direction not in (1, -1):
        raise _bad(where, f"'direction' must be +1 or -1, got {direction}")
    rec = StepRecord(
        episode=integer("episode"), seed=integer("seed"), step=step, direction=direction,
        heading_change_rad=abs(number("heading_change_rad")), n3d=number("n3d", 0.0), failed=flag("failed"),
        actions_n3d=vec("actions_n3d", float), actions_valid=vec("actions_valid", bool),
        action=integer("action") if d.get("action") is not None else None, collision=flag("collision"),
        map=str(d.get("map", "")), backend=str(d.get("backend", "")), camera_profile=str(d.get("camera_profile", "")),
        reason=str(d.get("reason", "")), next_actions_n3d=vec("next_actions_n3d", float),
        next_actions_valid=vec("next_actions_valid", bool))
    if rec.actions_valid is not None and rec.actions_valid.shape != rec.actions_n3d.shape:
        raise _bad(where, "'actions_valid' must have one entry per action, like 'actions_n3d'")
    return rec


def read_transitions(paths: str | Path | Iterable[str | Path], n_actions: int | None = None) -> list[StepRecord]:
    """Every record of one or more JSONL files (blank lines skipped), checked (:func:`parse_record`); duplicate
    ``(episode_key, step)`` is an error."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    out: list[StepRecord] = []
    seen: set = set()
    for path in paths:
        p = Path(path)
        try:
            lines = p.read_text().splitlines()
        except FileNotFoundError as e:
            raise InvalidInputError(f"{p}: no such transitions file") from e
        for i, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                d = json.loads(line)
            except json.JSONDecodeError as e:
                raise _bad(f"{p}:{i}", f"not JSON ({e})") from e
            r = parse_record(d, f"{p}:{i}", n_actions)
            key = (r.episode_key, r.step)
            if key in seen:
                raise _bad(f"{p}:{i}", f"duplicate step {r.step} of episode {r.episode_key}")
            seen.add(key)
            out.append(r)
    return out


def write_transitions(records: Iterable[StepRecord], path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("".join(json.dumps(r.to_json()) + "\n" for r in records))
    return p


def episodes(records: Sequence[StepRecord]) -> dict[tuple, list[StepRecord]]:
    """Records grouped by episode key (sorted), each episode in step order."""
    g: dict[tuple, list[StepRecord]] = {}
    for r in records:
        g.setdefault(r.episode_key, []).append(r)
    return {k: sorted(g[k], key=lambda r: r.step) for k in sorted(g)}


def split_episodes(records: Sequence[StepRecord], fractions: Sequence[float] = (0.6, 0.2, 0.2), *,
                   seed: int = 0) -> list[list[StepRecord]]:
    """Split by EPISODE (never by row) into parts of about ``fractions`` of the episodes, seeded."""
    f = np.asarray(fractions, dtype=float)
    if f.ndim != 1 or f.size < 2 or np.any(f <= 0) or not math.isclose(f.sum(), 1.0, abs_tol=1e-9):
        raise InvalidInputError(f"fractions must be >= 2 positive numbers summing to 1, got {list(fractions)}")
    eps = episodes(records)
    keys = list(eps)
    order = np.random.default_rng(seed).permutation(len(keys))
    bounds = np.round(np.cumsum(f) * len(keys)).astype(int)
    parts: list[list[StepRecord]] = []
    lo = 0
    for hi in bounds:
        parts.append([r for i in order[lo:hi] for r in eps[keys[i]]])
        lo = hi
    return parts


def transitions(records: Sequence[StepRecord], *, reward: PaperReward | None = None,
                n3d_max: float = N3D_MAX) -> list[Transition]:
    """:class:`~splam_filter.learning.train.Transition` of every record, in episode and step order; the reward
    is Eq. 2 of the logged features (``reward``, default the paper's); the next state is the next step's."""
    rw = reward or PaperReward()
    out: list[Transition] = []
    for key, steps in episodes(records).items():
        by_step = {r.step: r for r in steps}
        for r in steps:
            nxt_n3d, nxt_valid = r.next_actions_n3d, r.next_actions_valid
            if nxt_n3d is None and not r.failed and (r.step + 1) in by_step:
                n = by_step[r.step + 1]
                nxt_n3d, nxt_valid = n.actions_n3d, n.actions_valid
            rew = float(rw.reward(r.n3d, math.degrees(r.heading_change_rad), r.failed))
            out.append(Transition(r.n3d, int(direction_index(r.direction)), int(dtheta_bin(r.heading_change_rad)),
                                  rew, r.failed, r.collision, None if r.failed else nxt_n3d,
                                  None if r.failed else nxt_valid))
    return out


def record_random_walks(env, n_episodes: int, *, seed: int = 0, start_episode: int = 0, map: str = "",
                        backend: str = "", camera_profile: str = ""):
    """Yield the :class:`StepRecord` of ``n_episodes`` uniformly random walks over the valid actions on ``env``
    (a :class:`~splam_filter.learning.env.StepEnv` or anything with its interface), episode ``i`` reset with
    the seed derived from ``(seed, i)`` and its actions drawn from its own generator, so episodes can be
    collected in any order or process.  The labels are whatever the environment's failure judgement says."""
    from splam_filter.learning.train import _env_action_set

    aset = _env_action_set(env)
    u = getattr(env, "unwrapped", env)
    ecfg = getattr(u, "config", None)
    map = map or str(getattr(getattr(u, "spec_map", None), "name", "") or getattr(ecfg, "map", "") or "")
    backend = backend or str(getattr(ecfg, "backend", "") or "")
    camera_profile = camera_profile or str(getattr(ecfg, "camera_profile", "") or "")
    for i in range(start_episode, start_episode + n_episodes):
        ss = np.random.SeedSequence([int(seed), int(i), 7])
        env_seed = int(ss.generate_state(1)[0] & 0x7FFFFFFF)
        rng = np.random.default_rng(ss.spawn(1)[0])
        obs, _ = env.reset(seed=env_seed)
        done, step = False, 0
        while not done:
            valid = np.asarray(obs["valid"], dtype=bool)
            idx = np.flatnonzero(valid)
            if idx.size == 0:
                break
            a = int(rng.choice(idx))
            d, dtheta = aset.decode(a)
            n3d_before = np.array(obs["n3d"], dtype=float)
            obs, _r, term, trunc, info = env.step(a)
            step += 1
            v = info.get("failure")
            yield StepRecord(episode=i, seed=env_seed, step=step, direction=int(d), heading_change_rad=abs(float(dtheta)),
                             n3d=float(n3d_before[a]), failed=info.get("termination") == "slam_failure",
                             actions_n3d=n3d_before, actions_valid=valid.copy(), action=a,
                             collision=info.get("termination") == "collision", map=map, backend=backend,
                             camera_profile=camera_profile,
                             reason=v.reason.value if v is not None and hasattr(v, "reason") else "")
            done = term or trunc


def _replay(q: QTable, ts: Sequence[Transition], aset: ActionSet, alpha: float, gamma: float, tv: float,
            passes: int) -> tuple[QTable, int, int]:
    """``passes`` x :func:`~splam_filter.learning.train.apply_transition` over ``ts``, on one array: the same
    arithmetic in the same order (tests compare bit for bit), without a table object per update."""
    J, K = (np.asarray(x, dtype=np.intp) for x in aset.table_indices)
    prep = []
    for t in ts:
        if t.collision or (not t.failed and t.next_n3d is None):
            prep.append(None)
            continue
        s = int(q.state_bin(t.n3d))
        if t.failed:
            prep.append((s, t.direction_index, t.dtheta_bin, float(t.reward), None))
            continue
        sb = np.asarray(q.state_bin(t.next_n3d), dtype=np.intp)
        v = None if t.next_valid is None else np.asarray(t.next_valid, dtype=bool)
        idx = np.flatnonzero(v) if v is not None and v.any() else np.arange(aset.n_actions)
        prep.append((s, t.direction_index, t.dtheta_bin, float(t.reward), (sb[idx], J[idx], K[idx])))
    V = q.array.astype(float, copy=True)
    N = np.zeros(V.shape, dtype=np.int64) if q.visits is None else q.visits.astype(np.int64, copy=True)
    updates = skipped = 0
    for _ in range(passes):
        for p in prep:
            if p is None:
                skipped += 1
                continue
            s, j, k, r, nxt = p
            if nxt is None:
                target = r + gamma * float(tv) if tv else r
            else:
                target = r + gamma * float(V[nxt].max())
            V[s, j, k] += alpha * (target - V[s, j, k])
            N[s, j, k] += 1
            updates += 1
    return q.replace(V, visits=N), updates, skipped


def step_batch(records: Sequence[StepRecord]):
    """The logged steps as the :class:`~splam_filter.core.steps.StepBatch` a scorer receives (direction,
    |dtheta|, N3D; no trajectories, end poses or lengths are logged: NaN), for scoring them with any scorer
    that needs only those.  ``n3d_config`` is None: the log does not say which visibility test it used."""
    from splam_filter.core.steps import StepBatch

    th = np.array([r.heading_change_rad for r in records], dtype=float)
    return StepBatch(np.array([r.direction for r in records], dtype=np.int8), th,
                     np.array([int(round(r.n3d)) for r in records], dtype=np.int64),
                     end_heading_change_rad=th, max_heading_deviation_rad=th)


def calibrate_table(table: QTable, records: Sequence[StepRecord], backend: str, rule=None, **scorer_kwargs):
    """Choose ``table``'s threshold for SLAM ``backend`` on labelled ``records`` (separate from training)
    by :func:`~splam_filter.learning.calibration.choose_threshold` of a
    :class:`~splam_filter.core.scorers.QTableScorer` (``scorer_kwargs``), and record it in the metadata.
    Returns ``(the table with thresholds[backend] set, the ThresholdChoice)``."""
    from splam_filter.core.scorers import QTableScorer
    from splam_filter.learning.calibration import choose_threshold

    usable = [r for r in records if not r.collision]
    if not usable:
        raise InvalidInputError("calibrate_table needs labelled transitions")
    scores = QTableScorer(table, **scorer_kwargs).score(step_batch(usable), None)
    choice = choose_threshold(scores, [r.failed for r in usable], rule)
    return table.with_metadata(thresholds={backend: choice.threshold}), choice


@dataclass(frozen=True, eq=False)
class OfflineResult:
    table: QTable
    updates: int
    skipped: int  # no next state logged (and not failed), or collisions
    passes: int


def offline_q_learning(records: Sequence[StepRecord], *, alpha: float = 0.1, gamma: float = 0.5,
                       terminal: TerminalMode = TerminalMode.TERMINAL, absorbing_reward: float = -23.0,
                       passes: int = 1, table: QTable | None = None, action_set: ActionSet | None = None,
                       reward: PaperReward | None = None, n3d_max: float = N3D_MAX,
                       metadata: dict | None = None) -> OfflineResult:
    """Replay logged transitions through the online update (module docstring); deterministic."""
    from splam_filter.core.errors import ConfigError
    from splam_filter.learning.train import TrainConfig

    if isinstance(passes, bool) or not isinstance(passes, int) or passes < 1:
        raise ConfigError(f"passes must be an integer >= 1, got {passes!r}")
    cfg = TrainConfig(alpha=alpha, gamma=gamma, terminal=terminal, absorbing_reward=absorbing_reward)  # validates
    aset = action_set or ActionSet()
    ts = transitions(records, reward=reward, n3d_max=n3d_max)
    for t in ts:
        if t.next_n3d is not None and t.next_n3d.shape != (aset.n_actions,):
            raise InvalidInputError(f"logged per-action N3D has {t.next_n3d.shape[0]} entries; the action set has "
                                    f"{aset.n_actions} (log with the same ActionSet)")
    q = table if table is not None else QTable.constant(0.0, n3d_max=n3d_max)
    tv = cfg.terminal_value()
    q, updates, skipped = _replay(q, ts, aset, cfg.alpha, cfg.gamma, tv, passes)
    n_eps = len({r.episode_key for r in records})
    prov = (f"learned offline: Q-learning replay of {len(ts)} logged transitions ({n_eps} episodes) x {passes} "
            f"passes, alpha={alpha}, gamma={gamma}, terminal={terminal.value}")
    meta = {"alpha": alpha, "gamma": gamma, "terminal": {"mode": terminal.value, "value": tv},
            "policy": {"offline": "replay of logged random walks"}, "episodes": n_eps, "provenance": prov,
            "schedule": {"passes": passes}, **(metadata or {})}
    maps = sorted({r.map for r in records if r.map})
    backends = sorted({r.backend for r in records if r.backend})
    meta.setdefault("map", ",".join(maps) or None)
    meta.setdefault("slam_backend", ",".join(backends) or None)
    return OfflineResult(q.with_metadata(**meta), updates, skipped // passes, passes)


__all__ = ["OPTIONAL_FIELDS", "REQUIRED_FIELDS", "OfflineResult", "StepRecord", "calibrate_table", "episodes",
           "offline_q_learning", "step_batch",
           "parse_record", "read_transitions", "record_random_walks", "split_episodes", "transitions", "write_transitions"]
