"""The paper's trainer: tabular Q-learning with an incremental epsilon-greedy policy.

Algorithm 1 of Prasad et al. 2018 ("Incremental epsilon-Greedy Training"):
first ``random_episodes`` purely random episodes initialise the Q values
("initially, motions were randomly generated to learn an initial set of Q
values"); then ``epsilon`` starts at 0.1 and grows by 0.1 after each set of
``episodes_per_epsilon`` episodes up to 0.9.  NOTE: in the paper ``epsilon``
is the EXPLOITATION probability ("we keep increasing the exploitation
ratio"): with probability epsilon the greedy action, else a random one.

After every step: ``Q(s,a) += alpha * (r + gamma * max_a' Q(s',a') - Q(s,a))``
(:func:`~splam_filter.core.qtable.q_update`) with

* ``s`` = the N3D bin of the chosen action's predicted N3D (the state is per
  action: N3D is the overlap between the current and the next pose);
* ``a`` = (direction index, |dtheta| bin) of the action;
* the bootstrap ``max_a' Q(s', a')`` = ``max`` over the valid actions of the
  next observation of ``Q(bin(n3d'[a']), a')``: each next action has its own
  state bin, since N3D is the overlap between the current and the next pose
  (:meth:`EpsilonGreedyPolicy.best_value`, passed to ``q_update`` as
  ``next_value``);
* terminal (no bootstrap) when SLAM failed.  A collision ends the episode
  without an update: it says nothing about SLAM.  A truncated episode
  (step cap) bootstraps as usual.

``alpha`` and ``gamma`` are not given in the paper: 0.1 and 0.5 are OUR
choices.  Why not 0.9: every reward of Eq. 2 is negative (``w0 = -10``) and a
failure ENDS the episode, so failing stops the stream of negative rewards.
A safe step is worth ``R + gamma * V'`` with ``V' ~ R_best / (1 - gamma)``, a
failing one ``R - 10``; failing is ranked below a safe step only if
``gamma * |V'| < 10``, i.e. ``gamma < 10 / (10 + |R_best|)``.  With the
overlaps seen in the training room (best next step N3D ~ 300-500, so
``R_best ~ -5..-1.6``) ``gamma = 0.9`` ranks FAILING actions above safe ones
once the values converge (tests/learning/test_train.py shows it on a fake
environment); ``gamma = 0.5`` keeps the order for any ``|R_best| <= 10``.

The initial table is ``QTable.constant(0.0)`` (ours; every reward
is negative, so an all-zero table is optimistic and explores untried
actions).  Greedy ties are broken uniformly at random (seeded).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.qtable import QTable, n3d_bin, q_update
from splam_filter.learning.actions import ActionSet


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of :func:`train`.  Paper (Algorithm 1): ``epsilon_start = 0.1``,
    ``epsilon_step = 0.1``, ``epsilon_max = 0.9`` (epsilon = exploitation probability).
    Not in the paper (ours): ``random_episodes = 10``, ``episodes_per_epsilon = 10`` (the paper's N),
    ``alpha = 0.1``, ``gamma = 0.5`` (not 0.9: see the module docstring), ``initial_value = 0.0``.
    ``max_episodes``: stop after this many episodes in all (None: the whole schedule,
    ``random_episodes + episodes_per_epsilon * 9`` with the defaults).  ``seed``: the policy's generator and
    the environment's first reset."""

    random_episodes: int = 10
    episodes_per_epsilon: int = 10
    epsilon_start: float = 0.1
    epsilon_step: float = 0.1
    epsilon_max: float = 0.9
    alpha: float = 0.1
    gamma: float = 0.5
    initial_value: float = 0.0
    max_episodes: int | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("random_episodes", "episodes_per_epsilon", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ConfigError(f"TrainConfig.{name} must be an integer >= 0, got {v!r}")
        if self.episodes_per_epsilon < 1:
            raise ConfigError("TrainConfig.episodes_per_epsilon must be >= 1 (the paper's N episodes per epsilon)")
        if self.max_episodes is not None and (isinstance(self.max_episodes, bool) or not isinstance(
                self.max_episodes, (int, np.integer)) or self.max_episodes < 1):
            raise ConfigError(f"TrainConfig.max_episodes must be None or an integer >= 1, got {self.max_episodes!r}")
        for name in ("epsilon_start", "epsilon_step", "epsilon_max", "alpha", "gamma", "initial_value"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ConfigError(f"TrainConfig.{name} must be a finite number, got {v!r}")
        if not (0.0 <= self.epsilon_start <= self.epsilon_max <= 1.0):
            raise ConfigError("TrainConfig: need 0 <= epsilon_start <= epsilon_max <= 1 (epsilon = exploitation probability)")
        if self.epsilon_step <= 0:
            raise ConfigError("TrainConfig.epsilon_step must be > 0")
        if not 0.0 < self.alpha <= 1.0:
            raise ConfigError(f"TrainConfig.alpha must be in (0, 1], got {self.alpha}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ConfigError(f"TrainConfig.gamma must be in [0, 1], got {self.gamma}")

    def epsilons(self) -> list[float]:
        """The exploitation probabilities of the epsilon-greedy phase, one per set of episodes: 0.1, 0.2, ..., 0.9."""
        n = int(math.floor((self.epsilon_max - self.epsilon_start) / self.epsilon_step + 1e-9)) + 1
        return [round(self.epsilon_start + i * self.epsilon_step, 12) for i in range(n)]

    def schedule(self) -> list[float | None]:
        """Per episode: None for a purely random episode, else its epsilon (truncated at ``max_episodes``)."""
        out: list[float | None] = [None] * self.random_episodes
        for e in self.epsilons():
            out.extend([e] * self.episodes_per_epsilon)
        return out if self.max_episodes is None else out[: self.max_episodes]


class EpsilonGreedyPolicy:
    """With probability ``epsilon`` the valid action maximising ``Q(bin(n3d[a]), a)`` (ties: uniformly at
    random), otherwise a uniformly random valid action.  ``epsilon`` is the EXPLOITATION probability (paper)."""

    def __init__(self, action_set: ActionSet, rng: np.random.Generator | int | None = None) -> None:
        if not isinstance(action_set, ActionSet):
            raise TypeError(f"EpsilonGreedyPolicy needs an ActionSet, got {type(action_set).__name__}")
        if rng is None or isinstance(rng, (int, np.integer)):
            rng = np.random.default_rng(rng)
        if not isinstance(rng, np.random.Generator):
            raise InvalidInputError("rng must be a numpy.random.Generator or an integer seed")
        self.action_set = action_set
        self.rng = rng

    @staticmethod
    def _valid(obs: dict[str, np.ndarray], n: int) -> np.ndarray:
        valid = np.asarray(obs["valid"], dtype=bool).reshape(-1)
        if valid.shape != (n,):
            raise InvalidInputError(f"observation 'valid' must have shape ({n},), got {valid.shape}")
        return valid

    def greedy(self, obs: dict[str, np.ndarray], table: QTable) -> int:
        """The valid action of highest Q value (random among ties)."""
        valid = self._valid(obs, self.action_set.n_actions)
        idx = np.flatnonzero(valid)
        if idx.size == 0:
            raise InvalidInputError("no valid (collision-free) action in the observation; end the episode")
        q = self.action_set.q_values(table, obs["n3d"])[idx]
        best = idx[q == q.max()]
        return int(best[0] if best.size == 1 else self.rng.choice(best))

    def random(self, obs: dict[str, np.ndarray]) -> int:
        """A uniformly random valid action."""
        idx = np.flatnonzero(self._valid(obs, self.action_set.n_actions))
        if idx.size == 0:
            raise InvalidInputError("no valid (collision-free) action in the observation; end the episode")
        return int(self.rng.choice(idx))

    def act(self, obs: dict[str, np.ndarray], table: QTable, epsilon: float) -> int:
        if not (0.0 <= epsilon <= 1.0):
            raise InvalidInputError(f"epsilon (exploitation probability) must be in [0, 1], got {epsilon}")
        return self.greedy(obs, table) if self.rng.random() < epsilon else self.random(obs)

    def best(self, obs: dict[str, np.ndarray], table: QTable) -> tuple[int, float]:
        """``(N3D bin of the greedy action, its Q value)`` over the valid actions (all if none is valid):
        the ``s'`` and the bootstrap ``max_a' Q(bin(n3d'[a']), a')`` of the update."""
        valid = self._valid(obs, self.action_set.n_actions)
        idx = np.flatnonzero(valid) if valid.any() else np.arange(self.action_set.n_actions)
        n3d = np.asarray(obs["n3d"], dtype=float)
        q = self.action_set.q_values(table, n3d)[idx]
        i = int(np.argmax(q))
        return int(n3d_bin(n3d[idx[i]])), float(q[i])

    def best_bin(self, obs: dict[str, np.ndarray], table: QTable) -> int:
        """N3D bin of the greedy action (see :meth:`best`)."""
        return self.best(obs, table)[0]

    def best_value(self, obs: dict[str, np.ndarray], table: QTable) -> float:
        """``max_a' Q(bin(n3d'[a']), a')`` over the valid actions (see :meth:`best`)."""
        return self.best(obs, table)[1]


@dataclass(frozen=True)
class EpisodeRecord:
    """One training episode.  ``epsilon``: None for a random episode.  ``steps``: steps executed (the failing
    step included: the paper's "steps till SLAM failure" when ``termination == "slam_failure"``).
    ``termination``: "slam_failure" | "collision" | None; ``truncation``: "max_steps" | "no_valid_action" | None;
    ``failure_reason``: the FailureMonitor's reason of the last step ("none" if SLAM did not fail)."""

    index: int
    epsilon: float | None
    steps: int
    return_: float
    termination: str | None
    truncation: str | None
    failure_reason: str
    updates: int
    wall_s: float


@dataclass(frozen=True, eq=False)
class TrainResult:
    table: QTable
    episodes: tuple[EpisodeRecord, ...]
    config: TrainConfig
    env_description: str

    def steps_until_failure(self) -> list[int]:
        return [e.steps for e in self.episodes]

    def to_dict(self) -> dict[str, Any]:
        return {"config": asdict(self.config), "env": self.env_description, "provenance": self.table.provenance,
                "episodes": [asdict(e) for e in self.episodes]}

    def save(self, path) -> Path:
        """Write the training log (config, env, per-episode records) as JSON; save the table with ``table.save``."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_dict(), indent=2))
        return p


def _env_action_set(env) -> ActionSet:
    try:
        a = env.get_wrapper_attr("action_set")
    except AttributeError:
        a = None
    if not isinstance(a, ActionSet):
        raise TypeError("train needs an environment exposing an ActionSet as `action_set` (StepEnv does)")
    return a


def train(env, config: TrainConfig | None = None, table: QTable | None = None, *,
          on_episode: Callable[[EpisodeRecord, QTable], None] | None = None) -> TrainResult:
    """Run Algorithm 1 on ``env`` (a :class:`~splam_filter.learning.env.StepEnv` or anything with its
    interface) and return the learned table and the per-episode log.  ``table``: start from it
    (default ``QTable.constant(config.initial_value)``).  ``on_episode(record, table)`` after every episode."""
    cfg = config or TrainConfig()
    if not isinstance(cfg, TrainConfig):
        raise TypeError(f"train needs a TrainConfig, got {type(cfg).__name__}")
    actions = _env_action_set(env)
    q = table if table is not None else QTable.constant(cfg.initial_value, provenance="initial constant")
    if not isinstance(q, QTable):
        raise TypeError(f"table must be a QTable, got {type(q).__name__}")
    policy = EpsilonGreedyPolicy(actions, np.random.default_rng(cfg.seed))
    records: list[EpisodeRecord] = []
    for i, eps in enumerate(cfg.schedule()):
        t0 = time.perf_counter()
        obs, _ = env.reset(seed=cfg.seed if i == 0 else None)
        steps, ret, updates = 0, 0.0, 0
        info: dict[str, Any] = {}
        terminated = truncated = False
        while not (terminated or truncated):
            a = policy.random(obs) if eps is None else policy.act(obs, q, eps)
            obs, r, terminated, truncated, info = env.step(a)
            steps += 1
            ret += float(r)
            if info.get("termination") == "collision":
                continue  # says nothing about SLAM: no update
            failed = info.get("termination") == "slam_failure"
            s_next, v_next = (0, 0.0) if failed else policy.best(obs, q)
            q = q_update(q, int(info["state_bin"]), tuple(info["table_index"]), float(r), s_next, cfg.alpha,
                         cfg.gamma, terminal=failed, next_value=None if failed else v_next)
            updates += 1
        v = info.get("failure")
        reason = v.reason.value if v is not None and hasattr(v, "reason") else "none"
        rec = EpisodeRecord(i, eps, steps, ret, info.get("termination"), info.get("truncation"), reason, updates,
                            time.perf_counter() - t0)
        records.append(rec)
        if on_episode is not None:
            on_episode(rec, q)
    desc = repr(getattr(env, "unwrapped", env))
    prov = (f"learned: incremental epsilon-greedy Q-learning (Prasad et al. 2018, Alg. 1), {len(records)} episodes, "
            f"alpha={cfg.alpha}, gamma={cfg.gamma}, seed={cfg.seed}, on {desc}")
    return TrainResult(QTable(q.array, provenance=prov), tuple(records), cfg, desc)


__all__ = ["EpisodeRecord", "EpsilonGreedyPolicy", "TrainConfig", "TrainResult", "train"]
