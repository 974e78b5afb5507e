"""Replay logged random-walk episodes to score them with a scorer that needs the perception state.

The transitions file (:mod:`splam_filter.learning.offline`) carries the features the Q table, N3D and the SVM
read, not the SLAM map points and camera pose the next-best-view score needs
(:class:`~splam_filter.core.scorers.NbvScorer`).  With own SLAM an episode is deterministic given its reset
seed (``scripts/collect_transitions.py``: episode ``e`` resets with ``seed * 100000 + e``, the record's
``seed``), so it can be driven again: :func:`replay_episode` resets the environment with the record's seed,
and before each logged action scores every action from the current perception state and odometry pose
(:func:`~splam_filter.learning.evaluation.action_batch`), keeps the logged action's score, then drives it.

The replay is checked, not assumed, to be the logged episode: every :class:`ReplayedStep` carries the
replayed and the logged N3D and failure label; :func:`replay_agreement` counts where they differ.  The
labels used downstream are the REPLAYED ones (they belong to the state that was scored); an episode is
replayed until its logged end or the replay's own end (SLAM failure, collision), whichever is first.

Works with :class:`~splam_filter.learning.env.StepEnv` or anything with its interface
(:class:`~splam_filter.testing.fake_env.FakeStepEnv`).  Imports numpy only (plus the environment's).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np

from splam_filter.core.errors import InvalidInputError, ScorerError
from splam_filter.core.features import N3DConfig
from splam_filter.core.protocols import StepScorer
from splam_filter.core.types import Pose2D


@dataclass(frozen=True)
class ReplayedStep:
    """One replayed step: the logged action's ``score``, the replay's label and N3D beside the logged ones."""

    map: str
    backend: str
    seed: int
    episode: int
    step: int
    action: int
    score: float
    failed: bool  # the replay's label (SLAM failed during this step)
    collision: bool  # the replay's
    n3d: float  # the replay's predicted N3D of the action
    logged_failed: bool
    logged_n3d: float

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def replay_episode(env, steps: Sequence, scorer: StepScorer) -> list[ReplayedStep]:
    """Replay one logged episode (``steps``: its :class:`~splam_filter.learning.offline.StepRecord` s in step
    order, each with its ``action``) on ``env`` and score each logged action with ``scorer`` (module docstring)."""
    from splam_filter.learning.evaluation import action_batch
    from splam_filter.learning.train import _env_action_set

    if not isinstance(scorer, StepScorer):
        raise TypeError(f"replay_episode needs a StepScorer, got {type(scorer).__name__}")
    steps = sorted(steps, key=lambda r: r.step)
    if not steps:
        return []
    if len({r.episode_key for r in steps}) != 1:
        raise InvalidInputError("replay_episode: the records must come from one episode")
    if any(r.action is None for r in steps):
        raise InvalidInputError("replay_episode: every record needs its logged action (field 'action')")
    if [r.step for r in steps] != list(range(1, len(steps) + 1)):
        raise InvalidInputError(f"replay_episode: the episode's steps must be 1..n without gaps, got "
                                f"{[r.step for r in steps]} (a censored step cannot be replayed past)")
    aset = _env_action_set(env)
    u = getattr(env, "unwrapped", env)
    perception = getattr(u, "perception", None)
    n3d_config = getattr(getattr(u, "config", None), "n3d", None)
    n3d_config = n3d_config if isinstance(n3d_config, N3DConfig) else None
    obs, info = env.reset(seed=int(steps[0].seed))
    pose = info.get("pose", Pose2D(0.0, 0.0, 0.0))
    out: list[ReplayedStep] = []
    for r in steps:
        per = perception() if callable(perception) else None
        try:
            scores = np.asarray(scorer.score(action_batch(aset, pose, obs["n3d"], n3d_config=n3d_config), per),
                                dtype=float)
        except Exception as e:  # noqa: BLE001 - a failing scorer is a typed error
            raise ScorerError(f"scorer {scorer!r} raised {type(e).__name__}: {e}") from e
        a = int(r.action)
        n3d = float(np.asarray(obs["n3d"], dtype=float)[a])
        obs, _rew, te, tr, info = env.step(a)
        failed = bool(info.get("failed", False))
        collision = info.get("termination") == "collision"
        out.append(ReplayedStep(r.map, r.backend, int(r.seed), int(r.episode), int(r.step), a, float(scores[a]),
                                failed, collision, n3d, bool(r.failed), float(r.n3d)))
        new_pose = info.get("pose")
        if isinstance(new_pose, Pose2D):
            pose = new_pose
        if te or tr:
            break
    return out


def replay_agreement(replayed: Sequence[ReplayedStep], logged_steps: int | None = None) -> dict[str, Any]:
    """How closely a replay reproduced its log: steps replayed (of ``logged_steps``), labels that differ, the
    N3D of the action that differs, and the largest N3D difference."""
    lab = sum(s.failed != s.logged_failed for s in replayed)
    dn = [abs(s.n3d - s.logged_n3d) for s in replayed]
    out = {"steps_replayed": len(replayed), "labels_differ": int(lab), "n3d_differ": int(sum(d > 0 for d in dn)),
           "max_n3d_abs_diff": float(max(dn)) if dn else 0.0,
           "failures_replayed": int(sum(s.failed for s in replayed)),
           "failures_logged": int(sum(s.logged_failed for s in replayed))}
    if logged_steps is not None:
        out["steps_logged"] = int(logged_steps)
    return out


__all__ = ["ReplayedStep", "replay_agreement", "replay_episode"]
