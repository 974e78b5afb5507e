"""The paper's "steps till SLAM failure" experiment: each scorer filters a random walk.

"Comparison of average steps to SLAM failure using SVM, Localization Quality
based Next-best-view (NBV) and RL. The results are averaged over 10 episodes
each" (Prasad et al. 2018, Fig. 5).  Here, per episode: the environment is
reset with a seed derived from ``(seed, episode index)`` only -- so every
scorer starts from the same poses -- then at every step all actions are scored
(:func:`action_batch`: the environment's per-action N3D, each action's
direction and |dtheta|, its end pose from the odometry pose, and the current
perception state for scorers that need it, e.g.
:class:`~splam_filter.core.scorers.NbvScorer`), and a uniformly random action
among the valid ones scoring ``>= threshold`` is driven (the paper's filtered
random walk); if none is safe, the valid action with the best score (counted
in ``no_safe_steps``).  An episode ends as the environment says (SLAM failure,
collision, step cap).  Reported: steps per episode, how each ended, and the
distance driven.

Works with :class:`~splam_filter.learning.env.StepEnv` or anything with its
interface (:class:`~splam_filter.testing.fake_env.FakeStepEnv`).  Imports numpy
only (plus the environment's own dependencies).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from splam_filter.core.errors import ConfigError, ScorerError
from splam_filter.core.features import N3DConfig
from splam_filter.core.steps import StepBatch
from splam_filter.core.protocols import StepScorer
from splam_filter.core.types import Pose2D
from splam_filter.learning.actions import ActionSet


def action_batch(action_set: ActionSet, pose: Pose2D, n3d, *, n3d_config: N3DConfig | None = None) -> StepBatch:
    """Every action of ``action_set`` from ``pose`` as the :class:`StepBatch` a scorer receives (features:
    direction, |dtheta|, the given per-action N3D -- predicted with ``n3d_config`` --, end poses; trajectories
    built on access)."""
    n = action_set.n_actions
    th = np.abs(np.asarray(action_set.dthetas_rad, dtype=float))
    n3d = np.asarray(n3d, dtype=float).reshape(-1)
    if n3d.shape != (n,):
        raise ConfigError(f"n3d must have one value per action ({n}), got {n3d.shape}")
    return StepBatch(action_set.signs, th, np.round(n3d).astype(np.int64), end_poses=action_set.end_poses(pose),
                     length_m=np.full(n, action_set.step_length_m), duration_s=np.full(n, float(action_set.times_s[-1])),
                     end_heading_change_rad=th, max_heading_deviation_rad=th,
                     trajectories=lambda i: action_set.trajectory(pose, i), n3d_config=n3d_config)


@dataclass(frozen=True)
class WalkEpisode:
    index: int
    env_seed: int
    steps: int
    termination: str | None
    truncation: str | None
    distance_m: float
    no_safe_steps: int  # steps where no valid action scored >= threshold (the best-scoring one was driven)
    failure_reason: str | None = None  # the SLAM failure verdict's reason when the episode ended by one


@dataclass(frozen=True, eq=False)
class WalkResult:
    scorer: str
    threshold: float
    episodes: tuple[WalkEpisode, ...]

    @property
    def steps(self) -> np.ndarray:
        return np.array([e.steps for e in self.episodes])

    def summary(self) -> dict[str, Any]:
        s = self.steps
        fails = [e for e in self.episodes if e.termination == "slam_failure"]
        dist = sum(e.distance_m for e in self.episodes)
        return {"scorer": self.scorer, "threshold": self.threshold, "episodes": len(self.episodes),
                "steps_mean": float(s.mean()) if s.size else math.nan, "steps_std": float(s.std()) if s.size else math.nan,
                "steps_min": int(s.min()) if s.size else None, "steps_max": int(s.max()) if s.size else None,
                "slam_failures": len(fails), "distance_m": dist,
                "distance_per_failure_m": dist / len(fails) if fails else None,
                "no_safe_steps": int(sum(e.no_safe_steps for e in self.episodes)),
                "per_episode": [asdict(e) for e in self.episodes]}


def filtered_random_walk(env, scorer: StepScorer, threshold: float, *, episodes: int = 10, seed: int = 0,
                         start_episode: int = 0) -> WalkResult:
    """Run ``episodes`` random walks filtered by ``scorer`` at ``threshold`` (module docstring), episode indices
    ``start_episode ..`` (an episode's starts depend only on ``(seed, index)``, so runs can be split and resumed)."""
    from splam_filter.learning.train import _env_action_set

    if not isinstance(scorer, StepScorer):
        raise TypeError(f"filtered_random_walk needs a StepScorer, got {type(scorer).__name__}")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ConfigError(f"episodes must be an integer >= 1, got {episodes!r}")
    if not (isinstance(threshold, (int, float)) and not math.isnan(threshold)):
        raise ConfigError(f"threshold must be a number, got {threshold!r}")
    aset = _env_action_set(env)
    u = getattr(env, "unwrapped", env)
    perception = getattr(u, "perception", None)
    n3d_config = getattr(getattr(u, "config", None), "n3d", None)  # what the env predicts N3D with (StepEnvConfig.n3d)
    n3d_config = n3d_config if isinstance(n3d_config, N3DConfig) else None
    out = []
    for i in range(start_episode, start_episode + episodes):
        ss = np.random.SeedSequence([int(seed), int(i), 11])
        env_seed = int(ss.generate_state(1)[0] & 0x7FFFFFFF)
        rng = np.random.default_rng(ss.spawn(1)[0])
        obs, info = env.reset(seed=env_seed)
        pose = info.get("pose", Pose2D(0.0, 0.0, 0.0))
        steps = no_safe = 0
        dist = 0.0
        term = trunc = reason = None
        done = False
        while not done:
            valid = np.asarray(obs["valid"], dtype=bool)
            if not valid.any():
                trunc = "no_valid_action"
                break
            per = perception() if callable(perception) else None
            try:
                scores = np.asarray(scorer.score(action_batch(aset, pose, obs["n3d"], n3d_config=n3d_config), per), dtype=float)
            except Exception as e:  # noqa: BLE001 - a failing scorer is a typed error
                raise ScorerError(f"scorer {scorer!r} raised {type(e).__name__}: {e}") from e
            if scores.shape != (aset.n_actions,) or np.isnan(scores).any():
                raise ScorerError(f"scorer {scorer!r} returned shape {scores.shape} or NaN for {aset.n_actions} actions")
            safe = np.flatnonzero(valid & (scores >= threshold))
            if safe.size:
                a = int(rng.choice(safe))
            else:
                no_safe += 1
                idx = np.flatnonzero(valid)
                best = idx[scores[idx] == scores[idx].max()]
                a = int(best[0] if best.size == 1 else rng.choice(best))
            obs, _r, te, tr, info = env.step(a)
            steps += 1
            new_pose = info.get("pose")
            if isinstance(new_pose, Pose2D) and isinstance(pose, Pose2D):
                dist += math.hypot(new_pose.x - pose.x, new_pose.y - pose.y)
                pose = new_pose
            else:
                dist += aset.step_length_m
            term, trunc = info.get("termination"), info.get("truncation")
            if term == "slam_failure":
                reason = getattr(getattr(info.get("failure"), "reason", None), "value", None)
            done = bool(te or tr)
        out.append(WalkEpisode(i, env_seed, steps, term, trunc, dist, no_safe, reason))
    return WalkResult(repr(scorer), float(threshold), tuple(out))


def compare_scorers(env, scorers: dict[str, tuple[StepScorer, float]], *, episodes: int = 10,
                    seed: int = 0) -> dict[str, dict[str, Any]]:
    """:func:`filtered_random_walk` for every ``name -> (scorer, threshold)``, the same seeded starts for all."""
    return {name: filtered_random_walk(env, sc, th, episodes=episodes, seed=seed).summary()
            for name, (sc, th) in scorers.items()}


__all__ = ["WalkEpisode", "WalkResult", "action_batch", "compare_scorers", "filtered_random_walk"]
