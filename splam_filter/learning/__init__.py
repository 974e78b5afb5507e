"""Learning the paper's Q table: the action set, the episodic training environment and the trainer.

* :class:`~splam_filter.learning.actions.ActionSet`: the 82 one-metre arcs (numpy only).
* :class:`~splam_filter.learning.env.StepEnv`: a ``gymnasium.Env`` over the simulated robot, a SLAM backend and
  the failure judgement (needs the ``learning`` extra: gymnasium).  Imported lazily.
* :func:`~splam_filter.learning.train.train`: the paper's incremental epsilon-greedy Q-learning (Algorithm 1).
* :mod:`~splam_filter.learning.calibration` (thresholds, ROC), :mod:`~splam_filter.learning.baselines` (the SVM
  fit, scikit-learn), :mod:`~splam_filter.learning.offline` (logged transitions, offline Q-learning).

Importing this package registers the environment with gymnasium (when gymnasium is installed; the
environment module itself, with MuJoCo, is imported only by ``make``)::

    import gymnasium, splam_filter.learning
    env = gymnasium.make("splam_filter/StepEnv-v0", config=StepEnvConfig(...))
    # or, without importing first: gymnasium.make("splam_filter.learning:splam_filter/StepEnv-v0")
"""

from __future__ import annotations

from splam_filter.learning.actions import ActionSet
from splam_filter.learning.train import (EpisodeRecord, EpsilonGreedyPolicy, ExploitPolicy, TerminalMode, TrainConfig,
                                         TrainResult, train)

_LAZY = {"StepEnv", "StepEnvConfig", "default_backend_factory"}

#: the gymnasium id of :class:`~splam_filter.learning.env.StepEnv`
ENV_ID = "splam_filter/StepEnv-v0"


def register_envs() -> bool:
    """Register :data:`ENV_ID` with gymnasium (idempotent); False if gymnasium is not installed."""
    try:
        import gymnasium
    except ImportError:
        return False
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="splam_filter.learning.env:StepEnv", disable_env_checker=False)
    return True


register_envs()


def __getattr__(name: str):
    if name in _LAZY:  # the environment pulls in MuJoCo and gymnasium: only on demand
        from splam_filter.learning import env

        return getattr(env, name)
    raise AttributeError(f"module 'splam_filter.learning' has no attribute {name!r}")


__all__ = ["ENV_ID", "ActionSet", "EpisodeRecord", "EpsilonGreedyPolicy", "ExploitPolicy", "StepEnv", "StepEnvConfig",
           "TerminalMode", "TrainConfig", "TrainResult", "default_backend_factory", "register_envs", "train"]
