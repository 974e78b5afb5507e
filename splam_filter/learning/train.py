"""The paper's trainer: tabular Q-learning with an incremental epsilon schedule (Algorithm 1).

Algorithm 1 of Prasad et al. 2018 ("Incremental epsilon-Greedy Training"):
first ``random_episodes`` purely random episodes initialise the Q values
("initially, motions were randomly generated to learn an initial set of Q
values"); then ``epsilon`` starts at 0.1 and grows by 0.1 after each set of
``episodes_per_epsilon`` episodes up to 0.9.  NOTE: in the paper ``epsilon``
is the EXPLOITATION probability ("we keep increasing the exploitation
ratio"): with probability epsilon exploit, else a uniformly random valid action.

Exploiting (:class:`ExploitPolicy`): the paper's training is "random walks
with an Action Filter derived from the learnt Q values", so by default
(``FILTERED_RANDOM``) an exploiting step is a uniformly random action among
the valid ones the current table deems safe (``Q >= safe_threshold``, -10 by
default: the paper's filter threshold), and the best-Q action only if none
is.  ``ARGMAX`` (always the best-Q action, ties at random) is the textbook
alternative.  Both read the table as it is: a cell never visited keeps the
optimistic initial value and so looks safe -- which is what makes training try
it.  (The filter's :class:`~splam_filter.core.scorers.QTableScorer` does the
opposite: it does not trust unvisited cells.)

After every step: ``Q(s,a) += alpha * (r + gamma * max_a' Q(s',a') - Q(s,a))``
(:func:`~splam_filter.core.qtable.q_update`, through :func:`apply_transition`,
the one update rule also used by offline replay in
:mod:`splam_filter.learning.offline`) with

* ``s`` = the N3D bin of the chosen action's predicted N3D (the state is per
  action: N3D is the overlap between the current and the next pose);
* ``a`` = (direction index, |dtheta| bin) of the action;
* the bootstrap ``max_a' Q(s', a')`` = ``max`` over the valid actions of the
  next observation of ``Q(bin(n3d'[a']), a')`` (all actions if none is valid);
* on SLAM failure the bootstrap is the terminal value (:class:`TerminalMode`).
  A collision ends the episode without an update: it says nothing about
  SLAM.  A truncated episode (step cap) bootstraps as usual.
* the cell's visit count is incremented (:attr:`QTable.visits`).

Terminal handling and gamma (:class:`TerminalMode`; settle them with evidence:
the learned table must rank failing actions below safe ones on held-out
transitions, :mod:`splam_filter.learning.calibration`):

* ``TERMINAL`` (default, the paper's "an episode is the sequence of steps
  until SLAM failure"): failure ends the return.  Every reward of Eq. 2 is
  negative (``w0 = -10``), so failing also stops the stream of negative
  rewards: a safe step is worth ``R + gamma * V'`` with ``V' ~ R_best / (1 -
  gamma)``, a failing one ``R - 10``; failing ranks below a safe step only if
  ``gamma * |V'| < 10``, i.e. ``gamma < 10 / (10 + |R_best|)``.  With the
  overlaps of the training room (best next N3D ~ 300-500, ``R_best ~
  -5..-1.6``) ``gamma = 0.9`` ranks FAILING actions above safe ones once the
  values converge (tests/learning/test_train.py shows it on a fake
  environment); ``gamma = 0.5`` (our default; the paper gives neither alpha
  nor gamma) keeps the order for any ``|R_best| <= 10``.
* ``ABSORBING``: failure leads to an absorbing state that pays
  ``absorbing_reward`` per step forever, i.e. the bootstrap of a failing step
  is ``V_abs = absorbing_reward / (1 - gamma)`` -- equivalently a failure
  penalty that accounts for the lost future.  With the default
  ``absorbing_reward = -23`` (Eq. 2's worst step: N3D 0, 30 deg, failed) a
  failing step is worth at most ``-10 - 23 gamma / (1 - gamma)`` and a safe one
  at least ``-13 - 13 gamma / (1 - gamma)``: failing ranks below safe for any
  ``gamma > 0.23``, whatever the overlaps.  ``gamma < 1`` is required.

Parallel collection and determinism: episodes are generated in ROUNDS of
``round_episodes`` (default 2) episodes.  Every episode of a round acts on the
table as it was at the start of the round (a snapshot); its environment is
reset with its own seed and its policy draws from its own generator, both
derived from ``(seed, episode index)`` only.  After the round the parent
applies the episodes' updates in episode order, step by step -- the sequence
of updates online Q-learning would make; only the action choices lag by at
most one round.  The episodes of a round can therefore run in any process in
any order: :func:`train` with ``env_factory`` and ``workers=N`` (one
:class:`StepEnv` per worker process; 2 by default, one per core) returns the
same table as ``workers=1`` or an in-process ``env`` for the same ``seed`` and
``round_episodes`` -- provided each episode is a deterministic function of its
reset seed and the actions taken.  Our own SLAM is (tests/learning/test_env.py:
``check_env``'s determinism check); ORB-SLAM3 is not (its threads), so with it
the same seed gives a similar, not an identical, table.  Resuming
(``start_episode``, at a round boundary, from the table saved after that round)
continues the very same sequence.

The initial table is ``QTable.constant(0.0)`` (ours; every reward
is negative, so an all-zero table is optimistic and explores untried
actions).  Ties are broken uniformly at random (seeded).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import time
import traceback
from dataclasses import asdict, dataclass, replace
from enum import Enum
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from splam_filter.core.errors import ConfigError, DependencyNotInstalled, InvalidInputError, SimulationError
from splam_filter.core.qtable import QTable, _jsonable, camera_profile_dict, q_update
from splam_filter.learning.actions import ActionSet


class ExploitPolicy(Enum):
    """What an exploiting step does (module docstring)."""

    FILTERED_RANDOM = "filtered_random"  # paper: a random action among those the table deems safe; best-Q if none
    ARGMAX = "argmax"  # the best-Q action (ties at random)


class TerminalMode(Enum):
    """The bootstrap of a failing step (module docstring)."""

    TERMINAL = "terminal"  # 0: the return ends at the failure (paper)
    ABSORBING = "absorbing"  # absorbing_reward / (1 - gamma): the lost future as a penalty


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of :func:`train`.  Paper (Algorithm 1): ``epsilon_start = 0.1``,
    ``epsilon_step = 0.1``, ``epsilon_max = 0.9`` (epsilon = exploitation probability),
    ``exploit = FILTERED_RANDOM`` ("random walks with an Action Filter"), ``safe_threshold = -10`` (the paper's
    filter threshold).  Not in the paper (ours): ``random_episodes = 10``, ``episodes_per_epsilon = 10`` (the
    paper's N), ``alpha = 0.1``, ``gamma = 0.5`` with ``terminal = TERMINAL`` (see the module docstring),
    ``absorbing_reward = -23`` (used by ``ABSORBING`` only), ``initial_value = 0.0``, ``round_episodes = 2``
    (episodes per round of parallel collection: the result depends on it, not on the number of workers).
    ``max_episodes``: stop after this many episodes in all (None: the whole schedule,
    ``random_episodes + episodes_per_epsilon * 9`` with the defaults).  ``seed``: every episode's reset seed
    and policy generator derive from it and the episode index."""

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
    exploit: ExploitPolicy = ExploitPolicy.FILTERED_RANDOM
    safe_threshold: float = -10.0
    terminal: TerminalMode = TerminalMode.TERMINAL
    absorbing_reward: float = -23.0
    round_episodes: int = 2

    def __post_init__(self) -> None:
        for name in ("random_episodes", "episodes_per_epsilon", "seed", "round_episodes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ConfigError(f"TrainConfig.{name} must be an integer >= 0, got {v!r}")
        if self.episodes_per_epsilon < 1:
            raise ConfigError("TrainConfig.episodes_per_epsilon must be >= 1 (the paper's N episodes per epsilon)")
        if self.round_episodes < 1:
            raise ConfigError("TrainConfig.round_episodes must be >= 1")
        if self.max_episodes is not None and (isinstance(self.max_episodes, bool) or not isinstance(
                self.max_episodes, (int, np.integer)) or self.max_episodes < 1):
            raise ConfigError(f"TrainConfig.max_episodes must be None or an integer >= 1, got {self.max_episodes!r}")
        for name in ("epsilon_start", "epsilon_step", "epsilon_max", "alpha", "gamma", "initial_value",
                     "safe_threshold", "absorbing_reward"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ConfigError(f"TrainConfig.{name} must be a finite number, got {v!r}")
        if not (0.0 <= self.epsilon_start <= self.epsilon_max <= 1.0):
            raise ConfigError("TrainConfig: need 0 <= epsilon_start <= epsilon_max <= 1 (epsilon = exploitation probability)")
        if self.epsilon_step <= 0:
            raise ConfigError("TrainConfig.epsilon_step must be > 0")
        if not 0.0 < self.alpha <= 1.0:
            raise ConfigError(f"TrainConfig.alpha must be in (0, 1], got {self.alpha}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ConfigError(f"TrainConfig.gamma must be in [0, 1], got {self.gamma}")
        if not isinstance(self.exploit, ExploitPolicy):
            raise ConfigError(f"TrainConfig.exploit must be an ExploitPolicy, got {self.exploit!r}")
        if not isinstance(self.terminal, TerminalMode):
            raise ConfigError(f"TrainConfig.terminal must be a TerminalMode, got {self.terminal!r}")
        if self.terminal is TerminalMode.ABSORBING and self.gamma >= 1.0:
            raise ConfigError("TrainConfig: an absorbing failure state needs gamma < 1 (its value is r / (1 - gamma))")

    def epsilons(self) -> list[float]:
        """The exploitation probabilities of the epsilon phase, one per set of episodes: 0.1, 0.2, ..., 0.9."""
        n = int(math.floor((self.epsilon_max - self.epsilon_start) / self.epsilon_step + 1e-9)) + 1
        return [round(self.epsilon_start + i * self.epsilon_step, 12) for i in range(n)]

    def schedule(self) -> list[float | None]:
        """Per episode: None for a purely random episode, else its epsilon (truncated at ``max_episodes``)."""
        out: list[float | None] = [None] * self.random_episodes
        for e in self.epsilons():
            out.extend([e] * self.episodes_per_epsilon)
        return out if self.max_episodes is None else out[: self.max_episodes]

    def terminal_value(self) -> float:
        """The bootstrap of a failing step: 0 (TERMINAL) or ``absorbing_reward / (1 - gamma)`` (ABSORBING)."""
        if self.terminal is TerminalMode.TERMINAL:
            return 0.0
        return self.absorbing_reward / (1.0 - self.gamma)

    def episode_seeds(self, index: int) -> tuple[int, np.random.Generator]:
        """(the environment's reset seed, the policy's generator) of episode ``index``: from (seed, index) only."""
        ss = np.random.SeedSequence([int(self.seed), int(index)])
        env_ss, pol_ss = ss.spawn(2)
        return int(env_ss.generate_state(1)[0] & 0x7FFFFFFF), np.random.default_rng(pol_ss)

    def to_dict(self) -> dict[str, Any]:
        return _jsonable(self)


class EpsilonGreedyPolicy:
    """With probability ``epsilon`` exploit (``exploit``: a random valid action among those with
    ``Q(bin(n3d[a]), a) >= safe_threshold``, the best-Q one if none is -- the paper's filtered random walk --
    or the best-Q one, :class:`ExploitPolicy`), otherwise a uniformly random valid action.  ``epsilon`` is the
    EXPLOITATION probability (paper).  Ties of the best Q are broken uniformly at random."""

    def __init__(self, action_set: ActionSet, rng: np.random.Generator | int | None = None, *,
                 exploit: ExploitPolicy = ExploitPolicy.FILTERED_RANDOM, safe_threshold: float = -10.0) -> None:
        if not isinstance(action_set, ActionSet):
            raise TypeError(f"EpsilonGreedyPolicy needs an ActionSet, got {type(action_set).__name__}")
        if rng is None or isinstance(rng, (int, np.integer)):
            rng = np.random.default_rng(rng)
        if not isinstance(rng, np.random.Generator):
            raise InvalidInputError("rng must be a numpy.random.Generator or an integer seed")
        if not isinstance(exploit, ExploitPolicy):
            raise ConfigError(f"exploit must be an ExploitPolicy, got {exploit!r}")
        self.action_set = action_set
        self.rng = rng
        self.exploit = exploit
        self.safe_threshold = float(safe_threshold)

    @staticmethod
    def _valid(obs: dict[str, np.ndarray], n: int) -> np.ndarray:
        valid = np.asarray(obs["valid"], dtype=bool).reshape(-1)
        if valid.shape != (n,):
            raise InvalidInputError(f"observation 'valid' must have shape ({n},), got {valid.shape}")
        return valid

    def _valid_idx(self, obs) -> np.ndarray:
        idx = np.flatnonzero(self._valid(obs, self.action_set.n_actions))
        if idx.size == 0:
            raise InvalidInputError("no valid (collision-free) action in the observation; end the episode")
        return idx

    def greedy(self, obs: dict[str, np.ndarray], table: QTable) -> int:
        """The valid action of highest Q value (random among ties)."""
        idx = self._valid_idx(obs)
        q = self.action_set.q_values(table, obs["n3d"])[idx]
        best = idx[q == q.max()]
        return int(best[0] if best.size == 1 else self.rng.choice(best))

    def safe_actions(self, obs: dict[str, np.ndarray], table: QTable) -> np.ndarray:
        """The valid actions the table deems safe (``Q >= safe_threshold``)."""
        idx = self._valid_idx(obs)
        return idx[self.action_set.q_values(table, obs["n3d"])[idx] >= self.safe_threshold]

    def filtered(self, obs: dict[str, np.ndarray], table: QTable) -> int:
        """A uniformly random safe valid action; the greedy one if none is safe."""
        safe = self.safe_actions(obs, table)
        return int(self.rng.choice(safe)) if safe.size else self.greedy(obs, table)

    def exploiting(self, obs: dict[str, np.ndarray], table: QTable) -> int:
        return self.filtered(obs, table) if self.exploit is ExploitPolicy.FILTERED_RANDOM else self.greedy(obs, table)

    def random(self, obs: dict[str, np.ndarray]) -> int:
        """A uniformly random valid action."""
        return int(self.rng.choice(self._valid_idx(obs)))

    def act(self, obs: dict[str, np.ndarray], table: QTable, epsilon: float) -> int:
        if not (0.0 <= epsilon <= 1.0):
            raise InvalidInputError(f"epsilon (exploitation probability) must be in [0, 1], got {epsilon}")
        return self.exploiting(obs, table) if self.rng.random() < epsilon else self.random(obs)

    def best(self, obs: dict[str, np.ndarray], table: QTable) -> tuple[int, float]:
        """``(N3D bin of the greedy action, its Q value)`` over the valid actions (all if none is valid):
        the ``s'`` and the bootstrap ``max_a' Q(bin(n3d'[a']), a')`` of the update."""
        return best_next(self.action_set, table, obs["n3d"], obs["valid"])

    def best_bin(self, obs: dict[str, np.ndarray], table: QTable) -> int:
        return self.best(obs, table)[0]

    def best_value(self, obs: dict[str, np.ndarray], table: QTable) -> float:
        return self.best(obs, table)[1]


def best_next(action_set: ActionSet, table: QTable, n3d, valid=None) -> tuple[int, float]:
    """``(N3D bin, value)`` of ``max_a' Q(bin(n3d[a']), a')`` over the valid actions (all if none is valid)."""
    n3d = np.asarray(n3d, dtype=float).reshape(-1)
    q = action_set.q_values(table, n3d)
    if valid is not None:
        v = np.asarray(valid, dtype=bool).reshape(-1)
        if v.shape != q.shape:
            raise InvalidInputError(f"valid must have one entry per action ({q.shape[0]}), got {v.shape}")
        if v.any():
            idx = np.flatnonzero(v)
            i = int(idx[np.argmax(q[idx])])
            return int(table.state_bin(n3d[i])), float(q[i])
    i = int(np.argmax(q))
    return int(table.state_bin(n3d[i])), float(q[i])


# ------------------------------------------------------------------ transitions and the one update rule
@dataclass(frozen=True, eq=False)
class Transition:
    """One executed step, as the update needs it.

    ``n3d``: the executed action's predicted N3D; ``direction_index`` / ``dtheta_bin``: its table action;
    ``reward``; ``failed`` (SLAM failed: terminal); ``collision`` (no update); ``next_n3d`` / ``next_valid``:
    the (A,) per-action N3D and validity of the next state (None after a failure, or when not logged --
    then a non-failing step cannot be bootstrapped and is skipped).
    """

    n3d: float
    direction_index: int
    dtheta_bin: int
    reward: float
    failed: bool
    collision: bool = False
    next_n3d: np.ndarray | None = None
    next_valid: np.ndarray | None = None


def apply_transition(table: QTable, t: Transition, action_set: ActionSet, *, alpha: float, gamma: float,
                     terminal_value: float = 0.0) -> tuple[QTable, bool]:
    """Apply one transition's Q update; returns ``(new table, updated?)`` (collisions and non-failing steps
    without a logged next state are not learned from)."""
    if t.collision:
        return table, False
    s = int(table.state_bin(t.n3d))
    if t.failed:
        return q_update(table, s, (t.direction_index, t.dtheta_bin), float(t.reward), 0, alpha, gamma, True,
                        terminal_value=terminal_value), True
    if t.next_n3d is None:
        return table, False
    s_next, v_next = best_next(action_set, table, t.next_n3d, t.next_valid)
    return q_update(table, s, (t.direction_index, t.dtheta_bin), float(t.reward), s_next, alpha, gamma, False,
                    next_value=v_next), True


# ------------------------------------------------------------------ episodes
@dataclass(frozen=True)
class EpisodeRecord:
    """One training episode.  ``epsilon``: None for a random episode.  ``steps``: steps executed (the failing
    step included: the paper's "steps till SLAM failure" when ``termination == "slam_failure"``).
    ``termination``: "slam_failure" | "collision" | None; ``truncation``: "max_steps" | "no_valid_action" | None;
    ``failure_reason``: the FailureMonitor's reason of the last step ("none" if SLAM did not fail).
    ``env_seed``: the episode's reset seed; ``round``: its collection round; ``updates``: Q updates applied."""

    index: int
    epsilon: float | None
    steps: int
    return_: float
    termination: str | None
    truncation: str | None
    failure_reason: str
    updates: int
    wall_s: float
    env_seed: int = 0
    round: int = 0


@dataclass(frozen=True, eq=False)
class _Outcome:
    index: int
    record: EpisodeRecord
    transitions: tuple[Transition, ...]


def run_episode(env, table: QTable, config: TrainConfig, index: int, epsilon: float | None,
                action_set: ActionSet | None = None) -> _Outcome:
    """Run episode ``index`` on ``env`` acting on ``table`` (not updated here); its seeds come from
    ``config.episode_seeds(index)``.  Returns the record (``updates`` = learnable transitions) and transitions."""
    actions = action_set or _env_action_set(env)
    t0 = time.perf_counter()
    env_seed, rng = config.episode_seeds(index)
    policy = EpsilonGreedyPolicy(actions, rng, exploit=config.exploit, safe_threshold=config.safe_threshold)
    obs, _ = env.reset(seed=env_seed)
    steps, ret = 0, 0.0
    info: dict[str, Any] = {}
    out: list[Transition] = []
    terminated = truncated = False
    if not np.asarray(obs["valid"], dtype=bool).any():  # an env that starts boxed in: an empty episode, not a crash
        truncated, info = True, {"truncation": "no_valid_action"}
    while not (terminated or truncated):
        a = policy.random(obs) if epsilon is None else policy.act(obs, table, epsilon)
        n3d_a = float(np.asarray(obs["n3d"], dtype=float)[a])
        obs, r, terminated, truncated, info = env.step(a)
        steps += 1
        ret += float(r)
        failed = info.get("termination") == "slam_failure"
        collided = info.get("termination") == "collision"
        j, k = info.get("table_index", actions.table_index(a))
        nxt = None if (failed or collided) else np.array(obs["n3d"], dtype=float)
        nv = None if nxt is None else np.array(obs["valid"], dtype=bool)
        out.append(Transition(float(info.get("n3d", n3d_a)), int(j), int(k), float(r), failed, collided, nxt, nv))
    v = info.get("failure")
    reason = v.reason.value if v is not None and hasattr(v, "reason") else "none"
    learnable = sum(1 for t in out if not t.collision)
    rec = EpisodeRecord(index, epsilon, steps, ret, info.get("termination"), info.get("truncation"), reason, learnable,
                        time.perf_counter() - t0, env_seed, index // config.round_episodes)
    return _Outcome(index, rec, tuple(out))


@dataclass(frozen=True, eq=False)
class TrainResult:
    table: QTable
    episodes: tuple[EpisodeRecord, ...]
    config: TrainConfig
    env_description: str
    wall_s: float = 0.0
    workers: int = 1

    def steps_until_failure(self) -> list[int]:
        return [e.steps for e in self.episodes]

    def to_dict(self) -> dict[str, Any]:
        return {"config": self.config.to_dict(), "env": self.env_description, "provenance": self.table.provenance,
                "workers": self.workers, "wall_s": self.wall_s, "episodes": [asdict(e) for e in self.episodes]}

    def save(self, path) -> Path:
        """Write the training log (config, env, per-episode records) as JSON; save the table with ``table.save``."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_dict(), indent=2, default=str))
        return p


def load_episode_log(path) -> list[EpisodeRecord]:
    """The episode records of a training log written by :meth:`TrainResult.save` or ``splam-filter train``."""
    p = Path(path)
    try:
        d = json.loads(p.read_text())
        return [EpisodeRecord(**e) for e in d["episodes"]]
    except FileNotFoundError as e:
        raise InvalidInputError(f"{p}: no such training log") from e
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise InvalidInputError(f"{p}: not a training log ({type(e).__name__}: {e}); it is written by "
                                "TrainResult.save / splam-filter train") from e


def _env_action_set(env) -> ActionSet:
    try:
        a = env.get_wrapper_attr("action_set")
    except AttributeError:
        a = getattr(env, "action_set", None)
    if not isinstance(a, ActionSet):
        raise TypeError("train needs an environment exposing an ActionSet as `action_set` (StepEnv does)")
    return a


def describe_env(env) -> dict[str, Any]:
    """What a trained table records about its environment: repr, map, SLAM backend, camera profile, N3D config."""
    u = getattr(env, "unwrapped", env)
    cfg = getattr(u, "config", None)
    out: dict[str, Any] = {"repr": repr(u), "map": None, "slam_backend": None, "camera_profile": None, "n3d_config": None,
                           "reward": None}
    if cfg is not None:
        out["map"] = getattr(getattr(u, "spec_map", None), "name", None) or getattr(cfg, "map", None)
        out["slam_backend"] = getattr(cfg, "backend", None)
        if getattr(cfg, "n3d", None) is not None:
            out["n3d_config"] = _jsonable(cfg.n3d)
        if getattr(cfg, "reward", None) is not None:
            out["reward"] = _jsonable(cfg.reward)
    cam = getattr(u, "camera_model", None)
    if cam is not None:
        out["camera_profile"] = camera_profile_dict(cam, getattr(cfg, "camera_profile", None))
    return out


# ------------------------------------------------------------------ worker processes
def _worker_main(conn, env_factory) -> None:  # pragma: no cover - runs in the child process
    env = None
    try:
        env = env_factory()
        conn.send(("ready", {"describe": describe_env(env), "action_set": _env_action_set(env)}))
        while True:
            msg = conn.recv()
            if msg is None:
                break
            table, cfg, index, eps = msg
            try:
                conn.send(("ok", run_episode(env, table, cfg, index, eps)))
            except Exception as e:  # noqa: BLE001 - reported to the parent, which raises it
                conn.send(("error", (e, traceback.format_exc())))
    except Exception as e:  # noqa: BLE001
        try:
            conn.send(("error", (e, traceback.format_exc())))
        except Exception:  # noqa: BLE001
            pass
    finally:
        if env is not None:
            env.close()
        conn.close()


class _WorkerPool:
    """N child processes, each owning one environment made by ``env_factory`` (spawned: no inherited GL state)."""

    def __init__(self, env_factory: Callable[[], Any], workers: int) -> None:
        ctx = mp.get_context("spawn")
        self.conns, self.procs = [], []
        try:
            for _ in range(workers):
                a, b = ctx.Pipe()
                p = ctx.Process(target=_worker_main, args=(b, env_factory), daemon=True)
                p.start()
                b.close()
                self.conns.append(a)
                self.procs.append(p)
            hello = [self._recv(c) for c in self.conns]
        except BaseException:
            self.close()
            raise
        self.describe = hello[0]["describe"]
        self.action_set = hello[0]["action_set"]

    def _recv(self, conn):
        try:
            kind, payload = conn.recv()
        except EOFError as e:
            raise SimulationError("a training worker process died (see its output above)") from e
        if kind == "error":
            exc, tb = payload
            if isinstance(exc, BaseException):
                raise exc.__class__(*exc.args) if _reraisable(exc) else SimulationError(f"training worker failed:\n{tb}")
            raise SimulationError(f"training worker failed:\n{tb}")
        return payload

    def run(self, jobs: Sequence[tuple]) -> list[_Outcome]:
        """Run ``(table, cfg, index, eps)`` jobs on the idle workers as they free up; results in job order."""
        from multiprocessing.connection import wait

        pending = list(jobs)
        busy: dict[Any, int] = {}
        results: dict[int, _Outcome] = {}
        idle = list(self.conns)
        while pending or busy:
            while pending and idle:
                c = idle.pop()
                job = pending.pop(0)
                c.send(job)
                busy[c] = job[2]
            for c in wait(list(busy)):
                out = self._recv(c)
                results[busy.pop(c)] = out
                idle.append(c)
        return [results[j[2]] for j in jobs]

    def close(self) -> None:
        for c in self.conns:
            try:
                c.send(None)
            except (OSError, BrokenPipeError):
                pass
        for p in self.procs:
            p.join(timeout=30)
            if p.is_alive():
                p.terminate()
                p.join(timeout=5)
        for c in self.conns:
            c.close()


def _reraisable(exc: BaseException) -> bool:
    try:
        exc.__class__(*exc.args)
        return True
    except Exception:  # noqa: BLE001
        return False


class _Progress:
    """A tqdm bar: episode, epsilon, mean steps to failure at the current epsilon level."""

    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        self.bar = None
        if not enabled:
            return
        try:
            from tqdm import tqdm
        except ImportError as e:
            raise DependencyNotInstalled("tqdm", "learning", "the training progress bar") from e
        self.bar = tqdm(total=total, initial=initial, unit="ep", dynamic_ncols=True)
        self.level: dict[Any, list[int]] = {}

    def update(self, rec: EpisodeRecord) -> None:
        if self.bar is None:
            return
        key = rec.epsilon
        if rec.termination == "slam_failure":
            self.level.setdefault(key, []).append(rec.steps)
        s = self.level.get(key, [])
        self.bar.set_postfix(episode=rec.index + 1, eps="random" if key is None else f"{key:.1f}",
                             steps_to_failure=f"{np.mean(s):.1f}" if s else "-", refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def train(env=None, config: TrainConfig | None = None, table: QTable | None = None, *,
          env_factory: Callable[[], Any] | None = None, workers: int | None = None, start_episode: int = 0,
          previous: Sequence[EpisodeRecord] = (), on_episode: Callable[[EpisodeRecord, QTable], None] | None = None,
          on_round: Callable[[Sequence[EpisodeRecord], QTable], None] | None = None,
          progress: bool = False, hub: Any = None) -> TrainResult:
    """Run Algorithm 1 and return the learned table and the per-episode log.

    Either ``env`` (an environment with :class:`~splam_filter.learning.env.StepEnv`'s interface, run in this
    process) or ``env_factory`` (a picklable callable returning one; ``workers`` processes, default 2, each
    build their own).  ``table``: start from it (default ``QTable.constant(config.initial_value)``).
    ``start_episode``: resume at this episode index (a multiple of ``round_episodes``; ``table`` is then the
    table saved after the episode before; ``previous``: the earlier episode records, kept in the result).
    ``on_episode(record, table)`` after every episode's updates; ``on_round(records, table)`` after every
    round (save there to resume exactly).  ``progress``: a tqdm bar.  ``hub``: with ``env_factory`` the
    environments live in the workers, so the parent emits ``learning.step`` (reward, n3d, failed) and
    ``learning.episode`` events on this :class:`~splam_filter.core.events.EventHub` as it applies each
    episode (an in-process ``env`` emits its own).  Determinism: module docstring.
    """
    cfg = config or TrainConfig()
    if not isinstance(cfg, TrainConfig):
        raise TypeError(f"train needs a TrainConfig, got {type(cfg).__name__}")
    if (env is None) == (env_factory is None):
        raise ConfigError("train needs exactly one of env (in-process) or env_factory (worker processes)")
    if env is not None and workers not in (None, 1):
        raise ConfigError("workers > 1 needs env_factory (each worker process builds its own environment)")
    n_workers = 1 if env is not None else (2 if workers is None else workers)
    if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, got {workers!r}")
    sched = cfg.schedule()
    if isinstance(start_episode, bool) or not isinstance(start_episode, int) or not 0 <= start_episode <= len(sched):
        raise ConfigError(f"start_episode must be an integer in [0, {len(sched)}], got {start_episode!r}")
    if start_episode % cfg.round_episodes:
        raise ConfigError(f"start_episode ({start_episode}) must be a multiple of round_episodes ({cfg.round_episodes}): "
                          "resume from a table saved at the end of a round")
    q = table if table is not None else QTable.constant(cfg.initial_value, provenance="initial constant")
    if not isinstance(q, QTable):
        raise TypeError(f"table must be a QTable, got {type(q).__name__}")
    t_start = time.perf_counter()
    pool = None
    try:
        if env is not None:
            actions = _env_action_set(env)
            desc = describe_env(env)

            def run_round(jobs):
                return [run_episode(env, *job, action_set=actions) for job in jobs]
        else:
            pool = _WorkerPool(env_factory, n_workers)
            actions, desc = pool.action_set, pool.describe
            run_round = pool.run
        records: list[EpisodeRecord] = list(previous)
        bar = _Progress(len(sched), start_episode, progress)
        tv = cfg.terminal_value()
        try:
            for r0 in range(start_episode, len(sched), cfg.round_episodes):
                idx = list(range(r0, min(r0 + cfg.round_episodes, len(sched))))
                snapshot = q
                outcomes = run_round([(snapshot, cfg, i, sched[i]) for i in idx])
                done = []
                for o in outcomes:
                    n_up = 0
                    for t in o.transitions:
                        q, up = apply_transition(q, t, actions, alpha=cfg.alpha, gamma=cfg.gamma, terminal_value=tv)
                        n_up += up
                    rec = replace(o.record, updates=n_up)
                    if hub is not None and pool is not None:
                        _emit_episode(hub, o, rec)
                    records.append(rec)
                    done.append(rec)
                    q = _describe(q, cfg, desc, len(records), "partial")
                    if on_episode is not None:
                        on_episode(rec, q)
                    bar.update(rec)
                if on_round is not None:
                    on_round(done, q)
        finally:
            bar.close()
    finally:
        if pool is not None:
            pool.close()
    final = _describe(q, cfg, desc, len(records), "learned")
    return TrainResult(final, tuple(records), cfg, desc["repr"], time.perf_counter() - t_start, n_workers)


def _emit_episode(hub, o: _Outcome, rec: EpisodeRecord) -> None:
    from splam_filter.core.events import Kinds, emit

    for i, t in enumerate(o.transitions):
        emit(hub, Kinds.LEARNING_STEP, float(i), reward=t.reward, n3d=t.n3d, failed=t.failed, step=i + 1,
             episode=rec.index)
    emit(hub, Kinds.LEARNING_EPISODE, float(len(o.transitions)), steps=rec.steps, return_=rec.return_,
         termination=rec.termination, truncation=rec.truncation, reason=rec.failure_reason)


def _describe(q: QTable, cfg: TrainConfig, desc: dict[str, Any], n_episodes: int, status: str) -> QTable:
    """The table with its training metadata (module docstring of core.qtable)."""
    n_total = len(cfg.schedule())
    prov = (f"{status}: incremental epsilon Q-learning (Prasad et al. 2018, Alg. 1), {n_episodes} of {n_total} episodes, "
            f"exploit={cfg.exploit.value}, alpha={cfg.alpha}, gamma={cfg.gamma}, terminal={cfg.terminal.value}, "
            f"seed={cfg.seed}, on {desc['repr']}")
    meta = {"alpha": cfg.alpha, "gamma": cfg.gamma, "terminal": {"mode": cfg.terminal.value, "value": cfg.terminal_value()},
            "policy": {"exploit": cfg.exploit.value, "safe_threshold": cfg.safe_threshold},
            "seed": cfg.seed, "schedule": cfg.to_dict(), "episodes": n_episodes, "map": desc.get("map"),
            "slam_backend": desc.get("slam_backend"), "camera_profile": desc.get("camera_profile"),
            "n3d_config": desc.get("n3d_config"), "provenance": prov}
    if desc.get("reward") is not None:
        meta["reward"] = desc["reward"]
    return q.with_metadata(**meta)


__all__ = ["EpisodeRecord", "EpsilonGreedyPolicy", "ExploitPolicy", "TerminalMode", "TrainConfig", "TrainResult",
           "Transition", "apply_transition", "best_next", "describe_env", "load_episode_log", "run_episode", "train"]
