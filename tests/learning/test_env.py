"""StepEnv: config validation (fast) and ONE real episode slice (MuJoCo training room, own SLAM)."""

import math
import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from splam_filter.core.errors import ConfigError, SimulationError  # noqa: E402
from splam_filter.core.qtable import PaperReward, n3d_bin  # noqa: E402
from splam_filter.core.events import EventHub  # noqa: E402
from splam_filter.learning.env import LEARNING_EPISODE, LEARNING_STEP, StepEnv, StepEnvConfig  # noqa: E402
from splam_filter.learning.actions import ActionSet  # noqa: E402
from splam_filter.slam.failure import FailureReason, FailureVerdict  # noqa: E402


@pytest.mark.parametrize("kw", [dict(camera_profile="huge"), dict(backend="ptam"), dict(max_steps_per_episode=0),
                                dict(init_attempts=0), dict(start_clearance_m=-1.0), dict(init_distance_m=5.0),
                                dict(failure="strict"), dict(validity_pose="belief"), dict(start_view_max_plain=0.0),
                                dict(start_view_max_plain=1.5), dict(start_view_min_distance_m=-1.0),
                                dict(start_view_tries=0)])
def test_config_validation(kw):
    with pytest.raises(ConfigError):
        StepEnvConfig(**kw)


class CountingBackends:
    """Wraps the real own-SLAM factory and records which backends were closed (not a fake: real backends)."""

    def __init__(self):
        from splam_filter.learning.env import default_backend_factory

        self.make = default_backend_factory("own")
        self.made, self.closed = [], []

    def __call__(self, camera, seed):
        b = self.make(camera, seed)
        close = b.close

        def tracked_close():
            self.closed.append(b)
            close()

        b.close = tracked_close
        self.made.append(b)
        return b


@pytest.mark.slow
def test_reset_and_two_real_steps():
    hub = EventHub()
    events = []
    hub.subscribe(events.append, "learning.")
    backends = CountingBackends()
    env = StepEnv(StepEnvConfig(max_steps_per_episode=2), backend_factory=backends, hub=hub)
    try:
        assert env.observation_space["n3d"].shape == (82,) and env.action_space.n == 82
        obs, info = env.reset(seed=3)
        assert obs["n3d"].shape == (82,) and obs["n3d"].dtype == np.float64 and obs["valid"].dtype == bool
        assert env.observation_space.contains(obs)
        assert obs["n3d"].max() > 50  # the rich training room: SLAM tracks plenty of points after init
        assert np.all(obs["n3d"] >= 0) and obs["valid"].any()
        assert info["init_attempts"] >= 1 and len(backends.made) == info["init_attempts"]
        pose0 = info["pose"]
        # the straight forward step if it is free, else the straight backward one
        action = 20 if obs["valid"][20] else 61
        assert obs["valid"][action]
        obs1, r, terminated, truncated, info1 = env.step(action)
        n3d0 = float(obs["n3d"][action])
        assert r == pytest.approx(PaperReward().reward(n3d0, 0.0, info1["failed"]))
        assert info1["table_index"] == (0 if action == 20 else 1, 0) and info1["state_bin"] == n3d_bin(n3d0)
        assert isinstance(info1["failure"], FailureVerdict)
        if not info1["failed"]:
            assert info1["failure"].reason is FailureReason.NONE and not terminated
            assert math.hypot(info1["pose"].x - pose0.x, info1["pose"].y - pose0.y) == pytest.approx(1.0, abs=0.1)
            assert info1["frames"] > 60 and not truncated
            # a turning step: the reward charges its heading change
            a2 = int(np.flatnonzero(obs1["valid"])[-1])
            d2, th2 = env.action_set.decode(a2)
            obs2, r2, te2, tr2, info2 = env.step(a2)
            assert r2 == pytest.approx(PaperReward().reward(obs1["n3d"][a2], math.degrees(abs(th2)), info2["failed"]))
            assert te2 or tr2  # the cap of 2 steps
            if not te2:
                assert info2["truncation"] == "max_steps"
        else:
            assert terminated and info1["termination"] == "slam_failure"
        kinds = [e.kind for e in events]
        assert kinds.count(LEARNING_EPISODE) == 1 and kinds.count(LEARNING_STEP) in (1, 2)
        with pytest.raises(Exception):
            env.step(action)  # the episode ended: reset first
    finally:
        env.close()
    assert backends.made and set(map(id, backends.closed)) == set(map(id, backends.made))


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:.*maximum value is infinity")  # N3D has no upper bound (points tracked)
@pytest.mark.filterwarnings("ignore:.*different from the unwrapped version")  # made by gymnasium.make: wrapped
def test_gymnasium_check_env_passes_on_the_registered_env():
    """gymnasium's own checker on the env made through gymnasium.make (the id another RL library would use):
    spaces, seeding, deterministic resets and steps (infos included) for a seed."""
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    from splam_filter.learning import ENV_ID

    # the real env (MuJoCo, own SLAM, the failure rule) with short 0.3 m arcs every 15 deg: gymnasium's several
    # resets and steps stay cheap (127 s with the default 1 m arcs on an idle 2-core machine); two steps per
    # episode because the checker refuses an env that truncates after one
    cheap = StepEnvConfig(max_steps_per_episode=2,
                          actions=ActionSet(step_length_m=0.3, heading_step_rad=math.radians(15.0)))
    env = gymnasium.make(ENV_ID, config=cheap)
    try:
        assert isinstance(env.unwrapped, StepEnv) and env.unwrapped.config == cheap
        check_env(env, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.slow
@pytest.mark.orbslam3
def test_the_env_trains_with_orbslam3_too():
    """The backend factory is the only difference: ORB-SLAM3 in its child process, paced to the camera rate."""
    import importlib.util

    if importlib.util.find_spec("pyorbslam3") is None:
        pytest.skip("pyorbslam3 (the GPL-3 'orbslam3' extra) is not installed")
    with StepEnv(StepEnvConfig(backend="orbslam3", max_steps_per_episode=1)) as env:
        obs, info = env.reset(seed=3)
        assert obs["n3d"].max() > 0
        a = int(np.flatnonzero(obs["valid"])[0])
        obs, r, term, trunc, info = env.step(a)
        assert info["frames"] > 100 and (trunc or term)
        assert isinstance(info["failure"], FailureVerdict)


def test_the_env_builds_on_a_map_whose_centre_is_inside_a_wall():
    """map1's centre (5, 4) lies in a wall: the env parks the robot on a free start candidate instead of failing."""
    from splam_filter.sim.grid import obstacle_distance_m

    env = StepEnv(StepEnvConfig(map="map1"))
    try:
        p = env.robot.pose
        assert float(np.asarray(obstacle_distance_m(env.spec_map, np.array([[p.x, p.y]])))[0]) >= 0.3
    finally:
        env.close()


class FakeNeverInitialises:
    """A fake SLAM backend (unit test only): every frame NOT_INITIALIZED, as SLAM facing a plain wall."""

    def __init__(self):
        self.made = 0

    def __call__(self, camera, seed):
        from splam_filter.core.protocols import SlamOutput
        from splam_filter.core.types import TrackingState

        self.made += 1

        class _B:
            def track(self, image, t):
                return SlamOutput(t, TrackingState.NOT_INITIALIZED, None, np.zeros((0, 3)))

            def reset(self):
                pass

            def close(self):
                pass

        return _B()


def test_reset_tries_every_start_sample_then_names_the_fix():
    """A start that does not initialise is replaced by a new random one, ``max_start_samples`` times (the
    default is 20: 15 of 34 random starts in ``training`` fail with own SLAM, so 5 left ~1 reset in 60 failing)."""
    assert StepEnvConfig().max_start_samples == 20
    fake = FakeNeverInitialises()
    env = StepEnv(StepEnvConfig(max_start_samples=2, init_attempts=1, init_distance_m=0.1), backend_factory=fake)
    try:
        with pytest.raises(SimulationError, match="did not initialise .*at 2 random start poses.*raise init_attempts"):
            env.reset(seed=0)
        assert fake.made == 2  # one backend per manoeuvre, one manoeuvre per start
    finally:
        env.close()


def test_random_starts_face_texture_unless_asked_for_a_uniform_yaw():
    """The env sets the robot down facing texture (judged from the map file), not a plain wall or a near box."""
    from splam_filter.sim.view import faced_surfaces

    env = StepEnv(StepEnvConfig())
    uniform = StepEnv(StepEnvConfig(start_view_max_plain=None))
    try:
        hfov = 2.0 * math.atan2(0.5 * env.camera_model.width_px, env.camera_model.fx)
        env.np_random, uniform.np_random = np.random.default_rng(0), np.random.default_rng(0)
        views = [faced_surfaces(env.spec_map, env._sample_start(), hfov) for _ in range(40)]
        assert all(v.plain_fraction < 0.5 and v.median_distance_m >= 1.0 for v in views)
        raw = [faced_surfaces(env.spec_map, uniform._sample_start(), hfov) for _ in range(40)]
        bad = sum(v.plain_fraction >= 0.5 or (v.median_distance_m or 0.0) < 1.0 for v in raw)
        assert bad >= 5  # a uniform yaw faces plain walls or near boxes often in this room
    finally:
        env.close()
        uniform.close()


@pytest.mark.slow
def test_a_start_that_leaves_no_collision_free_action_is_replaced(monkeypatch):
    """After the manoeuvre the robot may be boxed in (no collision-free arc): reset samples another start instead of
    returning an observation no policy can act on."""
    env = StepEnv(StepEnvConfig())
    real = env._observe
    calls = []

    def boxed_in_first():
        o = real()
        calls.append(1)
        if len(calls) == 1:
            o = dict(o, valid=np.zeros_like(o["valid"]))
        return o

    monkeypatch.setattr(env, "_observe", boxed_in_first)
    try:
        obs, info = env.reset(seed=1)
        assert obs["valid"].any() and len(calls) == 2 and info["start_samples"] >= 2
    finally:
        env.close()
