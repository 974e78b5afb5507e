"""06 - Learn the Q table the way the paper does: 1 m steps in the training room until monocular SLAM fails.

``StepEnv`` (a gymnasium environment) places the robot at a random free pose of the MuJoCo ``training`` room,
initialises a fresh SLAM backend, and executes one of 82 one-metre arcs per step (forward or backward, 0-30 deg
to either side) while SLAM tracks every rendered frame and the failure judgement watches it against ground
truth.  ``train`` runs the paper's Algorithm 1: random episodes first, then epsilon-greedy episodes with the
exploitation probability epsilon growing 0.1 -> 0.9, a Q-learning update after every step.

The default budget (3 episodes) is a smoke run, far too short to learn anything: the paper's curve needs
hundreds of episodes.

    python examples/06_train_q_table.py [--episodes 3] [--out runs/qtable] [--max-steps 50] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from splam_filter.learning.env import StepEnv, StepEnvConfig  # noqa: E402
from splam_filter.learning.train import TrainConfig, train  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=3, help="episodes in all (the first is random)")
    ap.add_argument("--out", default="runs/qtable", help="output folder: qtable.npz and train_log.json")
    ap.add_argument("--max-steps", type=int, default=50, help="step cap per episode")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    # a tiny schedule: one random episode, then one episode per epsilon level (0.1, 0.2, ...)
    cfg = TrainConfig(random_episodes=1, episodes_per_epsilon=1, max_episodes=args.episodes, seed=args.seed)
    t0 = time.perf_counter()

    def report(rec, _table) -> None:
        eps = "random" if rec.epsilon is None else f"eps={rec.epsilon:.1f}"
        end = rec.termination or rec.truncation
        print(f"episode {rec.index:3d} {eps:>8}: {rec.steps:3d} steps, return {rec.return_:8.2f}, "
              f"ended by {end} ({rec.failure_reason}), {rec.wall_s:.1f} s")

    with StepEnv(StepEnvConfig(max_steps_per_episode=args.max_steps)) as env:
        print(env)
        result = train(env, cfg, on_episode=report)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table_path = result.table.save(out / "qtable.npz")
    log_path = result.save(out / "train_log.json")
    print(f"steps until failure: {result.steps_until_failure()}  ({time.perf_counter() - t0:.1f} s)")
    print(f"wrote {table_path} and {log_path}")
    print(result.table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
