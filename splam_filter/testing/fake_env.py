"""A fake of :class:`~splam_filter.learning.env.StepEnv` (its gymnasium interface, no simulator, no SLAM).

``FakeStepEnv``: observations are N3D uniform in ``[0, n3d_max)`` per action and a validity mask (all valid by
default); an action fails SLAM iff its |dtheta| bin is ``>= fail_from_bin``; episodes are capped at
``max_steps``.  Deterministic for a reset seed, so trainer tests can check parallel collection.  Needs
gymnasium (the ``learning`` extra).
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from splam_filter.core.qtable import PaperReward, n3d_bin
from splam_filter.learning.actions import ActionSet


@dataclass(frozen=True)
class FakeReason:
    value: str


@dataclass(frozen=True)
class FakeVerdict:
    reason: FakeReason


class FakeStepEnv(gym.Env):
    """StepEnv's interface over a synthetic failure rule (module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, fail_from_bin: int = 14, max_steps: int = 20, valid: np.ndarray | None = None,
                 n3d_max: float = 600.0) -> None:
        self.n3d_max = float(n3d_max)
        self.action_set = ActionSet()
        n = self.action_set.n_actions
        self.action_space = spaces.Discrete(n)
        self.observation_space = spaces.Dict({"n3d": spaces.Box(0.0, np.inf, (n,), np.float64),
                                              "valid": spaces.MultiBinary(n)})
        self.fail_from_bin = fail_from_bin
        self.max_steps = max_steps
        self.valid = np.ones(n, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
        self.reward_fn = PaperReward()
        self.resets = 0
        self.actions_taken: list[int] = []

    def _obs(self):
        return {"n3d": self.np_random.uniform(0.0, self.n3d_max, self.action_set.n_actions), "valid": self.valid.copy()}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.resets += 1
        self._t = 0
        self._o = self._obs()
        return self._o, {}

    def step(self, action):
        a = int(action)
        self.actions_taken.append(a)
        j, k = self.action_set.table_index(a)
        _, dtheta = self.action_set.decode(a)
        n3d = float(self._o["n3d"][a])
        failed = k >= self.fail_from_bin
        r = float(self.reward_fn.reward(n3d, np.degrees(abs(dtheta)), failed))
        self._t += 1
        self._o = self._obs()
        truncated = not failed and self._t >= self.max_steps
        info = {"table_index": (j, k), "state_bin": int(n3d_bin(n3d)), "n3d": n3d, "failed": failed,
                "termination": "slam_failure" if failed else None, "truncation": "max_steps" if truncated else None,
                "failure": FakeVerdict(FakeReason("lost" if failed else "none"))}
        return self._o, r, failed, truncated, info

    def __repr__(self) -> str:
        return f"<FakeStepEnv fail_from_bin={self.fail_from_bin}>"


__all__ = ["FakeReason", "FakeStepEnv", "FakeVerdict"]
