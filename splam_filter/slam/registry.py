"""The SLAM backends by name: ``own`` and ``orbslam3`` built in, a user's added with :func:`register_backend`.

A factory is ``factory(camera: CameraModel, seed: int) -> SlamBackend`` (a fresh backend; the training
environment makes one per episode and per initialisation attempt).  A factory that also takes a ``hub``
keyword gets the run's :class:`~splam_filter.core.events.EventHub` (the built-ins do, for their events).

>>> register_backend("my_vio", lambda camera, seed: MyBackend(camera))
>>> make_backend("my_vio", world.camera_model(), seed=0)

The demo, the CLI and :class:`~splam_filter.learning.env.StepEnv` read backends from here.  The
registry is the process's list of names (as gymnasium's env registry is); factories import their
heavy dependencies only when called.
"""

from __future__ import annotations

import inspect
from typing import Callable

from splam_filter.core.errors import ConfigError, UnknownBackendError
from splam_filter.core.events import EventHub
from splam_filter.core.protocols import SlamBackend
from splam_filter.core.types import CameraModel

BackendFactory = Callable[[CameraModel, int], SlamBackend]
"""(camera model, seed) -> a fresh SLAM backend."""


def _own(camera: CameraModel, seed: int, hub: EventHub | None = None) -> SlamBackend:
    from splam_filter.slam.own import OwnSlam, OwnSlamConfig

    return OwnSlam(camera, OwnSlamConfig(seed=seed), hub=hub)


def _orbslam3(camera: CameraModel, seed: int, hub: EventHub | None = None) -> SlamBackend:
    from splam_filter.slam.orbslam3 import OrbSlam3Backend, OrbSlam3Config

    return OrbSlam3Backend(camera, OrbSlam3Config(), hub=hub)  # ORB-SLAM3 takes no seed


_FACTORIES: dict[str, tuple[BackendFactory, bool]] = {"own": (_own, True), "orbslam3": (_orbslam3, True)}


def _takes_hub(factory: Callable) -> bool:
    try:
        params = inspect.signature(factory).parameters
    except (TypeError, ValueError):  # a builtin without a signature
        return False
    return "hub" in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


def register_backend(name: str, factory: BackendFactory, *, replace: bool = False) -> None:
    """Add ``factory`` under ``name`` (a non-empty string).  Re-registering a name needs ``replace=True``."""
    if not isinstance(name, str) or not name.strip() or name != name.strip():
        raise ConfigError(f"a backend name must be a non-empty string without surrounding spaces, got {name!r}")
    if not callable(factory):
        raise TypeError(f"a backend factory must be callable (camera, seed) -> SlamBackend, got {type(factory).__name__}")
    if name in _FACTORIES and not replace:
        raise ConfigError(f"SLAM backend {name!r} is already registered; pass replace=True to replace it")
    _FACTORIES[name] = (factory, _takes_hub(factory))


def backend_names() -> tuple[str, ...]:
    """The registered names, built-ins first."""
    return tuple(_FACTORIES)


def check_backend(name: object) -> str:
    """``name`` if registered, else :class:`UnknownBackendError`."""
    if not isinstance(name, str) or name not in _FACTORIES:
        raise UnknownBackendError(name, backend_names())
    return name


def backend_factory(name: str) -> BackendFactory:
    """The factory registered under ``name`` as a ``(camera, seed) -> SlamBackend`` callable."""
    factory, _ = _FACTORIES[check_backend(name)]

    def make(camera: CameraModel, seed: int) -> SlamBackend:
        return factory(camera, seed)

    make.__name__ = make.__qualname__ = f"make_{name}_backend"
    return make


def make_backend(name: str, camera: CameraModel, seed: int = 0, hub: EventHub | None = None) -> SlamBackend:
    """A fresh backend ``name`` for ``camera`` (seeded where the backend takes a seed; ``hub`` for its events)."""
    factory, takes_hub = _FACTORIES[check_backend(name)]
    backend = factory(camera, seed, hub=hub) if (takes_hub and hub is not None) else factory(camera, seed)
    if not hasattr(backend, "track"):
        raise TypeError(f"the factory of SLAM backend {name!r} returned {type(backend).__name__}, not a SlamBackend")
    return backend


__all__ = ["BackendFactory", "UnknownBackendError", "backend_factory", "backend_names", "check_backend",
           "make_backend", "register_backend"]
