"""The SLAM backend registry: built-ins, a user's backend, typed errors listing the names."""

import math

import pytest

from splam_filter.core.errors import ConfigError, UnknownBackendError
from splam_filter.core.types import CameraModel
from splam_filter.slam import registry
from splam_filter.slam.registry import backend_factory, backend_names, check_backend, make_backend, register_backend

CAM = CameraModel.from_fovy(64, 48, math.radians(45.0))


class FakeBackend:
    def __init__(self, camera, seed, hub=None):
        self.camera, self.seed, self.hub = camera, seed, hub

    def track(self, image, t):
        raise AssertionError("not tracked here")

    def reset(self):
        pass

    def close(self):
        pass


@pytest.fixture
def clean_registry(monkeypatch):
    monkeypatch.setattr(registry, "_FACTORIES", dict(registry._FACTORIES))


def test_builtins_are_registered_and_unknown_names_list_them():
    assert backend_names()[:2] == ("own", "orbslam3")
    with pytest.raises(UnknownBackendError) as e:
        make_backend("ptam", CAM)
    assert isinstance(e.value, ConfigError) and "own, orbslam3" in str(e.value) and "register_backend" in str(e.value)
    with pytest.raises(UnknownBackendError):
        check_backend(3)


def test_a_users_backend_is_made_by_name_with_its_seed_and_hub(clean_registry):
    register_backend("fake", lambda camera, seed: FakeBackend(camera, seed))
    b = make_backend("fake", CAM, seed=7, hub=object())  # a factory without a hub parameter gets none
    assert isinstance(b, FakeBackend) and b.seed == 7 and b.hub is None and b.camera is CAM
    register_backend("fake_hub", FakeBackend)
    hub = object()
    assert make_backend("fake_hub", CAM, seed=1, hub=hub).hub is hub
    assert backend_factory("fake")(CAM, 3).seed == 3 and "fake" in backend_names()


def test_registration_is_checked(clean_registry):
    with pytest.raises(ConfigError, match="already registered"):
        register_backend("own", FakeBackend)
    register_backend("own", FakeBackend, replace=True)
    assert isinstance(make_backend("own", CAM), FakeBackend)
    with pytest.raises(ConfigError):
        register_backend(" ", FakeBackend)
    with pytest.raises(TypeError):
        register_backend("x", 42)
    register_backend("not_a_backend", lambda camera, seed: object())
    with pytest.raises(TypeError, match="not a SlamBackend"):
        make_backend("not_a_backend", CAM)


def test_the_env_config_and_the_demo_config_read_the_registry(clean_registry):
    from splam_filter.demo import DemoConfig
    from splam_filter.learning.env import StepEnvConfig

    with pytest.raises(UnknownBackendError):
        StepEnvConfig(backend="ptam")
    with pytest.raises(UnknownBackendError):
        DemoConfig(backends=("own", "ptam"))
    register_backend("fake", lambda camera, seed: FakeBackend(camera, seed))
    assert StepEnvConfig(backend="fake").backend == "fake" and DemoConfig(backends=("fake",)).backends == ("fake",)
