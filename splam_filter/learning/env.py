"""The episodic training environment of the paper: 1 m steps until monocular SLAM fails.

An episode (Prasad et al. 2018, Sec. IV-A, "an episode is the sequence of
steps until SLAM failure"): the robot is placed at a random free pose of the
training map, a FRESH SLAM backend is initialised with a short forward-back
manoeuvre, then every :meth:`StepEnv.step` drives one action of the
:class:`~splam_filter.learning.actions.ActionSet` (a 1 m arc, forward or
backward, 0-30 deg to either side) frame by frame with the closed-loop step the
navigator uses (:mod:`splam_filter.loop`): each rendered frame's sensor data goes
to SLAM and, with wheel odometry, to the metric frame
(:class:`~splam_filter.slam.session.SlamSession`), and the frame with its ground
truth to the one failure judgement (:class:`~splam_filter.slam.session.SlamJudge`,
the only user of ground truth).

Observation (a dict, before each step): ``n3d`` (A,) float -- for every
action, the map points SLAM tracks in the current frame (mapped into the
odometry frame through the SLAM-to-odometry Sim(3)) predicted visible from
the action's END camera pose (:func:`~splam_filter.core.features.predict_n3d`,
the paper's state N3D); ``valid`` (A,) bool -- the action's arc is collision
free on the map's occupancy grid (checked from the odometry pose).

Reward: the paper's Eq. 2 (:class:`~splam_filter.core.qtable.PaperReward`)
of the chosen action's predicted N3D, its |dtheta| in degrees and whether
SLAM failed during the step.  ``terminated`` when SLAM failed
(``info["termination"] == "slam_failure"``) or the robot collided
(``"collision"``: not a SLAM outcome, reward computed with Phi = 0; the
trainer does not learn from it); ``truncated`` after
``max_steps_per_episode`` steps (``info["truncation"] == "max_steps"``; the
paper notes such a cap) or when no action is collision free
(``"no_valid_action"``).

The robot executes each arc relative to where it truly is (a perfect path
follower, as in :mod:`splam_filter.sim.navigator`): an action is a motion relative
to the robot, so its arc is laid from the true pose; everything the agent sees
(observation, ``info["pose"]``) comes from SLAM and odometry.  A start pose whose
initialisation manoeuvre collides is abandoned for the next random start.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from splam_filter.core.errors import ConfigError, DependencyNotInstalled, SimulationError  # noqa: E402
from splam_filter.core.events import EventHub, Kinds, emit  # noqa: E402
from splam_filter.core.features import N3DConfig, predict_n3d, world_from_cameras  # noqa: E402
from splam_filter.core.protocols import SlamBackend  # noqa: E402
from splam_filter.core.qtable import PaperReward, n3d_bin  # noqa: E402
from splam_filter.core.types import PerceptionState, Pose2D  # noqa: E402
from splam_filter.learning.actions import ActionSet  # noqa: E402
from splam_filter.loop import InitRule, Perception, StepStatus, execute, initialise, slam_perception  # noqa: E402
from splam_filter.slam.failure import FailureConfig  # noqa: E402
from splam_filter.slam.registry import BackendFactory, backend_factory, check_backend  # noqa: E402

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError as e:  # pragma: no cover - gymnasium is in the `learning` extra
    raise DependencyNotInstalled("gymnasium", "learning", "the Q-learning training environment") from e

#: event kinds emitted by the environment (payloads in :class:`StepEnv`'s docstring and core.events.Kinds)
LEARNING_STEP = Kinds.LEARNING_STEP
LEARNING_EPISODE = Kinds.LEARNING_EPISODE

CAMERA_PROFILES = ("fast", "default")
#: where ``obs["valid"]`` is checked from (StepEnvConfig.validity_pose)
VALIDITY_POSES = ("odometry", "true")


def _pos_int(name: str, v: Any, lo: int = 1) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise ConfigError(f"StepEnvConfig.{name} must be an integer >= {lo}, got {v!r}")


@dataclass(frozen=True)
class StepEnvConfig:
    """Configuration of :class:`StepEnv`.  Defaults:

    * ``map = "training"``: the built-in 7 m x 10 m training room (the paper trains in a 7 m x 10 m map),
      or a path to a map ``.toml``;
    * ``camera_profile = "fast"`` (320x240 at 30 Hz; ``"default"``: 640x480);
    * ``backend = "own"`` (our keyframe SLAM; ``"orbslam3"`` needs the extra; any name registered with
      :func:`splam_filter.slam.registry.register_backend`), used by the default factory;
    * ``failure``: the one failure rule's defaults (:class:`FailureConfig`);
    * ``max_steps_per_episode = 50``: the cap the paper suggests (its episodes end only at SLAM failure);
    * ``init_attempts = 3`` manoeuvres (each with a fresh backend) per start pose, ``max_start_samples = 20``
      start poses before :meth:`StepEnv.reset` gives up; ``init_distance_m = 0.4`` (the navigator's).  Measured
      in ``training`` with own SLAM at the fast profile (2026-12-18, seeds 0-18): 15 of 34 random start poses
      did not initialise (a uniform yaw often faces a plain wall or a near box), so 5 samples left about 1 reset
      in 60 failing -- one in every unseeded ``check_env``, and in a long training run; with 20 the chance
      is ~1e-7 and a failing sample costs ~3 s;
    * ``start_clearance_m = 0.4``: random starts are uniform over grid cells at least this far from any obstacle,
      with a uniform random yaw; ``grid_resolution_m = 0.05``;
    * ``start_view_max_plain = 0.5``, ``start_view_min_distance_m = 1.0``, ``start_view_tries = 30``: a start is
      redrawn (position and yaw, up to ``start_view_tries`` times, then the last draw is kept) until the camera's
      horizontal field of view, cast on the map file's walls and boxes (:func:`splam_filter.sim.view.faced_surfaces`),
      falls on plain surfaces for less than this share and on surfaces at a median distance of at least this --
      the environment placing the robot where a monocular SLAM can start, as one would set a robot down; the robot
      senses nothing of it.  ``start_view_max_plain = None``: uniform yaw, as before.  Measured
      (``scripts/start_sampling_check.py``, ``training``, own SLAM, 20 seeded resets each, 2026-12-18): 31 start
      poses and 56 manoeuvres with the rule against 36 and 72 with a uniform yaw (12 and 9 resets initialised at
      the first pose): a modest gain -- most starts that fail to initialise already face texture;
    * ``actions``, ``n3d``, ``reward``: the action set, the N3D visibility test and the paper's reward;
    * ``validity_pose = "odometry"``: the pose ``obs["valid"]`` (collision-free arcs on the grid) is checked
      from -- the agent's wheel-odometry belief (training and collection), or ``"true"``: the pose the arc is
      executed from (a simulator-side action mask; the steps-till-failure experiment uses it so that odometry
      drift, several times the 5 cm clearance after ten metres, does not end an episode in a wall).  N3D and
      ``info["pose"]`` come from SLAM and odometry either way.
    """

    map: str = "training"
    camera_profile: str = "fast"
    backend: str = "own"
    failure: FailureConfig = field(default_factory=FailureConfig)
    max_steps_per_episode: int = 50
    init_attempts: int = 3
    max_start_samples: int = 20
    init_distance_m: float = 0.4
    start_clearance_m: float = 0.4
    start_view_max_plain: float | None = 0.5
    start_view_min_distance_m: float = 1.0
    start_view_tries: int = 30
    grid_resolution_m: float = 0.05
    actions: ActionSet = field(default_factory=ActionSet)
    n3d: N3DConfig = field(default_factory=N3DConfig)
    reward: PaperReward = field(default_factory=PaperReward)
    validity_pose: str = "odometry"

    def __post_init__(self) -> None:
        if not isinstance(self.map, (str, os.PathLike)) or not str(self.map):
            raise ConfigError(f"StepEnvConfig.map must be a built-in map name or a .toml path, got {self.map!r}")
        object.__setattr__(self, "map", str(self.map))
        if self.camera_profile not in CAMERA_PROFILES:
            raise ConfigError(f"StepEnvConfig.camera_profile must be one of {CAMERA_PROFILES}, got {self.camera_profile!r}")
        check_backend(self.backend)  # UnknownBackendError (a ConfigError) names the registered ones
        for name, typ in (("failure", FailureConfig), ("actions", ActionSet), ("n3d", N3DConfig), ("reward", PaperReward)):
            if not isinstance(getattr(self, name), typ):
                raise ConfigError(f"StepEnvConfig.{name} must be a {typ.__name__}, got {type(getattr(self, name)).__name__}")
        if self.validity_pose not in VALIDITY_POSES:
            raise ConfigError(f"StepEnvConfig.validity_pose must be one of {VALIDITY_POSES}, got {self.validity_pose!r}")
        _pos_int("max_steps_per_episode", self.max_steps_per_episode)
        _pos_int("init_attempts", self.init_attempts)
        _pos_int("max_start_samples", self.max_start_samples)
        _pos_int("start_view_tries", self.start_view_tries)
        if self.start_view_max_plain is not None and not (
                isinstance(self.start_view_max_plain, (int, float)) and 0 < self.start_view_max_plain <= 1):
            raise ConfigError(f"StepEnvConfig.start_view_max_plain must be None or within (0, 1], "
                              f"got {self.start_view_max_plain!r}")
        if not (isinstance(self.start_view_min_distance_m, (int, float)) and math.isfinite(self.start_view_min_distance_m)
                and self.start_view_min_distance_m >= 0):
            raise ConfigError(f"StepEnvConfig.start_view_min_distance_m must be a finite number >= 0, "
                              f"got {self.start_view_min_distance_m!r}")
        if not (isinstance(self.init_distance_m, (int, float)) and 0.05 <= self.init_distance_m <= 2.0):
            raise ConfigError(f"StepEnvConfig.init_distance_m must be within 0.05..2 m, got {self.init_distance_m!r}")
        for name in ("start_clearance_m", "grid_resolution_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"StepEnvConfig.{name} must be a finite number > 0, got {v!r}")


def default_backend_factory(name: str) -> BackendFactory:
    """The factory of a registered backend by name (:func:`splam_filter.slam.registry.backend_factory`)."""
    return backend_factory(name)


class StepEnv(gym.Env):
    """The paper's training environment (module docstring) as a :class:`gymnasium.Env`.

    ``action_space``: ``Discrete(A)`` over :attr:`action_set` (82 by default).
    ``observation_space``: ``Dict(n3d=Box(0, inf, (A,)), valid=MultiBinary(A))``.

    ``info`` of :meth:`step`: ``pose`` (odometry Pose2D after the step), ``failure`` (the
    :class:`FailureVerdict` of the first failing frame, else of the last frame), ``failed`` (bool),
    ``termination`` (None | "slam_failure" | "collision"), ``truncation`` (None | "max_steps" |
    "no_valid_action"), ``table_index`` ((direction_index, dtheta_bin) of the action), ``state_bin``
    (N3D bin of the action's predicted N3D), ``n3d`` (that prediction), ``direction``, ``dtheta_rad``,
    ``frames``, ``step`` (1-based).  Of :meth:`reset`: ``pose``, ``start_pose``,
    ``init_attempts`` (manoeuvres run), ``start_samples`` (start poses tried), ``backend_seed``.  The infos
    are deterministic for a seed (gymnasium's ``check_env`` passes); wall times go only into the
    ``learning.step`` events (``wall_s``) and :attr:`last_wall_s`.

    Events on ``hub``: ``learning.step`` (the step's info without the verdict object, plus ``action``,
    ``reward``, ``reason``) and ``learning.episode`` (``steps``, ``return_``, ``termination``,
    ``truncation``, ``reason``) when an episode ends.

    ``backend_factory``: (camera model, seed) -> a fresh backend (default: ``config.backend`` from
    :mod:`splam_filter.slam.registry`).  Call :meth:`close` (or use ``with``) to free the backend and the
    MuJoCo world.
    """

    metadata = {"render_modes": []}

    def __init__(self, config: StepEnvConfig | None = None, *, backend_factory: BackendFactory | None = None,
                 hub: EventHub | None = None) -> None:
        from splam_filter.sim.grid import map_to_grid, obstacle_distance_m
        from splam_filter.sim.maps import load_map
        from splam_filter.sim.robot import DiffDriveRobot
        from splam_filter.sim.world import CameraConfig, World

        self.config = config or StepEnvConfig()
        if not isinstance(self.config, StepEnvConfig):
            raise TypeError(f"StepEnv needs a StepEnvConfig, got {type(self.config).__name__}")
        cfg = self.config
        self.hub = hub
        self.backend_factory = backend_factory or default_backend_factory(cfg.backend)
        self.action_set = cfg.actions
        n = self.action_set.n_actions
        self.action_space = spaces.Discrete(n)
        self.observation_space = spaces.Dict({
            "n3d": spaces.Box(0.0, np.inf, (n,), np.float64),
            "valid": spaces.MultiBinary(n),
        })
        self.spec_map = load_map(cfg.map)
        self.grid = map_to_grid(self.spec_map, cfg.grid_resolution_m)
        camera = CameraConfig.fast() if cfg.camera_profile == "fast" else CameraConfig.default()
        self.world = World.from_spec(self.spec_map, camera)
        self.camera_model = self.world.camera_model()
        # start candidates: free cell centres far enough from every obstacle
        h, w = self.grid.occupied.shape
        res = self.grid.resolution_m
        ox, oy = self.grid.origin_xy
        jj, ii = np.meshgrid(np.arange(w), np.arange(h))
        xy = np.column_stack([ox + (jj.ravel() + 0.5) * res, oy + (ii.ravel() + 0.5) * res])
        free = ~self.grid.occupied.ravel()
        keep = free & (np.asarray(obstacle_distance_m(self.spec_map, xy)) >= cfg.start_clearance_m)
        self._start_xy = xy[keep]
        if self._start_xy.shape[0] == 0:
            raise ConfigError(f"map {self.spec_map.name!r} has no cell {cfg.start_clearance_m} m clear of obstacles; "
                              "lower StepEnvConfig.start_clearance_m")
        # parked on a free start candidate (the world's centre may be inside a wall); reset() moves it
        x0, y0 = self._start_xy[0]
        self.robot = DiffDriveRobot(self.world, start=Pose2D(float(x0), float(y0), 0.0))
        self._backend: SlamBackend | None = None
        self._perception: Perception | None = None  # the episode's SLAM session (source) and its failure judge
        self._obs: dict[str, np.ndarray] | None = None
        self._steps = 0
        self._return = 0.0
        self._done = True
        self._closed = False
        self.last_wall_s = 0.0  # wall time of the last reset() or step()

    # ------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self._closed:
            raise SimulationError("this StepEnv was closed; create a new one")
        t0 = time.perf_counter()
        cfg = self.config
        self._close_backend()
        attempts = 0
        for k in range(cfg.max_start_samples):
            start = self._sample_start()
            seeds: list[int] = []
            init = initialise(self.robot, self.np_random, lambda: self._open_perception(seeds),
                              attempts=cfg.init_attempts, distance_m=cfg.init_distance_m, rule=InitRule.READY,
                              start=start)
            attempts += init.attempts
            if init.initialized:
                self._perception = init.perception
                self._steps, self._return, self._done = 0, 0.0, False
                self._obs = self._observe()
                if not self._obs["valid"].any():  # boxed in after the manoeuvre: no episode starts here
                    self._close_backend()
                    continue
                info = {"pose": self.robot.odometry, "start_pose": start, "init_attempts": attempts,
                        "start_samples": k + 1, "backend_seed": seeds[-1]}
                self.last_wall_s = time.perf_counter() - t0
                return self._obs, info
            self._close_backend()
        raise SimulationError(
            f"SLAM did not initialise (or left no collision-free action) at {cfg.max_start_samples} random start poses "
            f"({cfg.init_attempts} manoeuvres each) in map {self.spec_map.name!r}; check the map's textures and free "
            "space, or raise init_attempts / max_start_samples"
        )

    def step(self, action):
        if self._done or self._obs is None:
            raise SimulationError("StepEnv.step called before reset() or after the episode ended; call reset()")
        t0 = time.perf_counter()
        cfg = self.config
        a = self.action_set._check(action)
        direction, dtheta = self.action_set.decode(a)
        n3d = float(self._obs["n3d"][a])
        # the arc laid from where the robot truly is: the simulated path follower executes the relative motion
        out = execute(self.robot, self.action_set.trajectory(self.robot.pose, a), self.np_random,
                      self._perception)  # type: ignore[arg-type]
        if out.status is StepStatus.LIMIT_VIOLATION:
            raise SimulationError(f"action {a} violates the robot's limits ({out.message}); slow the ActionSet down")
        collided = out.status is StepStatus.COLLISION
        failed = out.failed
        reward = float(cfg.reward.reward(n3d, math.degrees(abs(dtheta)), failed))
        self._steps += 1
        self._return += reward
        termination = "slam_failure" if failed else ("collision" if collided else None)
        terminated = termination is not None
        self._obs = self._observe() if not failed else self._empty_obs()
        truncation = None
        if not terminated:
            if self._steps >= cfg.max_steps_per_episode:
                truncation = "max_steps"
            elif not self._obs["valid"].any():
                truncation = "no_valid_action"
        truncated = truncation is not None
        j, k = self.action_set.table_index(a)
        info = {
            "pose": self.robot.odometry, "failure": out.failure if failed else out.verdict, "failed": failed,
            "termination": termination, "truncation": truncation, "table_index": (j, k),
            "state_bin": int(n3d_bin(n3d)), "n3d": n3d, "direction": direction, "dtheta_rad": dtheta,
            "frames": out.frames, "step": self._steps,
            # both rules' evidence for this step (the configured rule decided ``failed``)
            **self._step_evidence(),
        }
        if collided:
            info["collision"] = out.collision
        v = info["failure"]
        reason = v.reason.value if v is not None else "none"
        self.last_wall_s = time.perf_counter() - t0
        emit(self.hub, LEARNING_STEP, self.robot.clock_s, action=a, reward=reward, reason=reason, wall_s=self.last_wall_s,
             **{key: val for key, val in info.items() if key != "failure"})
        if terminated or truncated:
            self._done = True
            emit(self.hub, LEARNING_EPISODE, self.robot.clock_s, steps=self._steps, return_=self._return,
                 termination=termination, truncation=truncation, reason=reason)
        return self._obs, reward, terminated, truncated, info

    def close(self) -> None:
        self._close_backend()
        if not self._closed:
            self._closed = True
            self.world.close()

    def __enter__(self) -> "StepEnv":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"<StepEnv map={self.spec_map.name!r} {self.config.camera_profile} backend={self.config.backend} "
                f"actions={self.action_set.n_actions}>")

    __str__ = __repr__  # gymnasium's Env.__str__ would hide the configuration

    # ------------------------------------------------------------ internals
    def _sample_start(self) -> Pose2D:
        cfg = self.config
        tries = 1 if cfg.start_view_max_plain is None else cfg.start_view_tries
        for _ in range(tries):
            x, y = self._start_xy[int(self.np_random.integers(self._start_xy.shape[0]))]
            pose = Pose2D(float(x), float(y), float(self.np_random.uniform(-math.pi, math.pi)))
            if cfg.start_view_max_plain is None or self._start_view_ok(pose):
                return pose
        return pose  # no draw faced texture: keep the last one (reset() samples again if SLAM does not start)

    def _start_view_ok(self, pose: Pose2D) -> bool:
        """Does the camera at ``pose`` face enough texture, far enough away, to start SLAM (from the map file)?"""
        from splam_filter.sim.view import faced_surfaces

        cam = self.camera_model
        view = faced_surfaces(self.spec_map, pose, 2.0 * math.atan2(0.5 * cam.width_px, cam.fx))
        d = view.median_distance_m
        return (view.plain_fraction < self.config.start_view_max_plain  # type: ignore[operator]
                and d is not None and d >= self.config.start_view_min_distance_m)

    def _close_backend(self) -> None:
        b, self._backend = self._backend, None
        self._perception = None
        if b is not None:
            b.close()

    def _open_perception(self, seeds: list[int]) -> Perception:
        """A fresh backend (its seed drawn from the env's generator and appended to ``seeds``) as the episode's
        SLAM session and failure judge; the previous attempt's backend is closed first."""
        seed = int(self.np_random.integers(2**31))
        seeds.append(seed)
        self._close_backend()
        self._backend = self.backend_factory(self.camera_model, seed)
        return slam_perception(self._backend, self.world, failure=self.config.failure, hub=self.hub,
                               backend_name=self.config.backend)

    def _step_evidence(self) -> dict[str, Any]:
        sm = self._perception.judge.monitor.step_summary  # type: ignore[union-attr]
        return {"step_translation_error_m": sm.max_translation_error_m,
                "step_rotation_error_deg": sm.max_rotation_error_deg, "absolute_failed": sm.failed_absolute_rule}

    @property
    def last_slam_output(self):
        """What the SLAM backend reported for the last frame (a :class:`~splam_filter.core.protocols.SlamOutput`),
        None before the first frame of an episode."""
        return None if self._perception is None else self._perception.source.last

    def perception(self) -> PerceptionState | None:
        """The current perception state (SLAM points and pose in the odometry frame), None without a tracked frame."""
        return None if self._perception is None else self._perception.source.perception()

    def _empty_obs(self) -> dict[str, np.ndarray]:
        n = self.action_set.n_actions
        at = self.robot.odometry if self.config.validity_pose == "odometry" else self.robot.pose
        return {"n3d": np.zeros(n), "valid": self.action_set.valid_mask(at, self.grid)}

    def _observe(self) -> dict[str, np.ndarray]:
        pose = self.robot.odometry
        obs = self._empty_obs()
        p = self.perception()
        if p is not None and p.points_world.shape[0]:
            ends = self.action_set.end_poses(pose)
            obs["n3d"] = predict_n3d(p.points_world, world_from_cameras(ends, self.camera_model), self.camera_model,
                                     self.config.n3d, world_from_camera_now=p.world_from_camera).astype(np.float64)
        return obs


__all__ = ["BackendFactory", "LEARNING_EPISODE", "LEARNING_STEP", "StepEnv", "StepEnvConfig", "default_backend_factory"]
