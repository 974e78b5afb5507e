"""Learning the paper's Q table: the action set, the episodic training environment and the trainer.

* :class:`~splam_filter.learning.actions.ActionSet`: the 82 one-metre arcs (numpy only).
* :class:`~splam_filter.learning.env.StepEnv`: a ``gymnasium.Env`` over the simulated robot, a SLAM backend and
  the failure judgement (needs the ``learning`` extra: gymnasium).  Imported lazily.
* :func:`~splam_filter.learning.train.train`: the paper's incremental epsilon-greedy Q-learning (Algorithm 1).
"""

from __future__ import annotations

from splam_filter.learning.actions import ActionSet
from splam_filter.learning.train import EpisodeRecord, EpsilonGreedyPolicy, TrainConfig, TrainResult, train

_LAZY = {"StepEnv", "StepEnvConfig", "default_backend_factory"}


def __getattr__(name: str):
    if name in _LAZY:  # the environment pulls in MuJoCo and gymnasium: only on demand
        from splam_filter.learning import env

        return getattr(env, name)
    raise AttributeError(f"module 'splam_filter.learning' has no attribute {name!r}")


__all__ = ["ActionSet", "EpisodeRecord", "EpsilonGreedyPolicy", "StepEnv", "StepEnvConfig", "TrainConfig",
           "TrainResult", "default_backend_factory", "train"]
