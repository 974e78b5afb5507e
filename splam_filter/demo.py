"""The demo: a scripted drive through a map, tracked by each SLAM backend.

``splam-filter drive`` renders the robot's camera in MuJoCo along the
``reference_loop`` drive (or another scripted drive), feeds the frames to
each backend, scores it with the one failure judgement and a Sim(3)-aligned
ATE, prints a table, and writes ``results.json`` (with the resolved config)
and ``demo.rrd`` (open with ``rerun demo.rrd``).
"""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import time
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from splam_filter.core.errors import ConfigError  # noqa: E402
from splam_filter.core.events import EventHub, Kinds  # noqa: E402
from splam_filter.slam.registry import check_backend, make_backend  # noqa: E402,F401  (make_backend: re-exported)

#: the built-in backends the demo runs by default (any registered name may be asked for)
BACKENDS = ("own", "orbslam3")


@dataclass(frozen=True)
class DemoConfig:
    """``map``: built-in name or .toml path; ``drive``: a scripted drive of :mod:`splam_filter.sim.drives`;
    ``profile``: camera profile (``default`` 640x480, ``fast`` 320x240), both 30 Hz;
    ``runs``: repetitions per backend; ``rrd``: write the rerun log (of the first run of each backend)."""

    map: str = "training"
    drive: str = "reference_loop"
    backends: tuple[str, ...] = BACKENDS
    profile: str = "default"
    out_dir: str = "runs/demo"
    seed: int = 0
    runs: int = 1
    rrd: bool = True

    def __post_init__(self) -> None:
        from splam_filter.sim.drives import DRIVES

        if not self.backends:
            raise ConfigError("demo needs at least one backend (own, orbslam3)")
        for b in self.backends:
            check_backend(b)  # UnknownBackendError (a ConfigError) lists the registered names
        if self.profile not in ("default", "fast"):
            raise ConfigError(f"unknown camera profile {self.profile!r}; choose default or fast")
        if self.drive not in DRIVES:
            raise ConfigError(f"unknown drive {self.drive!r}; choose from {', '.join(DRIVES)}")
        if not (isinstance(self.runs, int) and self.runs >= 1):
            raise ConfigError(f"runs must be an integer >= 1, got {self.runs!r}")


def run_drive_with_backend(world, drive, backend_name: str, *, seed: int, hub: EventHub | None = None,
                           failure=None):
    """Drive ``drive`` in ``world`` once and score ``backend_name`` on it.  Returns a DriveEvaluation."""
    from splam_filter.sim.robot import DiffDriveRobot
    from splam_filter.slam.evaluate import evaluate_frames

    robot = DiffDriveRobot(world, start=drive.trajectory.start, hub=hub)
    backend = make_backend(backend_name, world.camera_model(), hub=hub, seed=seed)
    try:
        frames = robot.drive(drive.trajectory, np.random.default_rng(seed))
        ev = evaluate_frames(frames, backend, backend_name=backend_name, drive_name=drive.name,
                             base_from_camera=world.camera.base_from_camera(), failure=failure, hub=hub)
    finally:
        backend.close()
    if not frames.result.ok:
        raise ConfigError(f"the scripted drive {drive.name!r} did not complete: {frames.result.message}")
    return ev


def summarise(values: list[float]) -> dict[str, float]:
    v = [x for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))]
    if not v:
        return {"median": math.nan, "min": math.nan, "max": math.nan}
    return {"median": float(statistics.median(v)), "min": float(min(v)), "max": float(max(v))}


def _git_commit() -> str | None:
    import subprocess

    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True,
                               timeout=5, cwd=Path(__file__).resolve().parent).stdout.strip()
        return (out.stdout.strip() + ("+dirty" if dirty else "")) if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


#: the packages whose builds decide a run's numbers (a new numpy / OpenBLAS / OpenCV build can move a chaotic closed-loop
#: run as a thread count does): their versions go with every results file
NUMERIC_PACKAGES = ("numpy", "scipy", "opencv-python-headless", "mujoco", "casadi", "ruckig", "ompl", "threadpoolctl")


def package_versions() -> dict[str, str | None]:
    """Installed versions of :data:`NUMERIC_PACKAGES` (None: not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {}
    for name in NUMERIC_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def machine_info() -> dict[str, Any]:
    return {
        "packages": package_versions(),
        "git_commit": _git_commit(),
        "load_avg": list(os.getloadavg()),
        "date_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
    }


def run_demo(cfg: DemoConfig, *, printer=print) -> dict[str, Any]:
    from splam_filter.sim.drives import DRIVES
    from splam_filter.sim.maps import load_map
    from splam_filter.sim.world import CameraConfig, World

    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    spec = load_map(cfg.map)
    camera = CameraConfig.fast() if cfg.profile == "fast" else CameraConfig.default()
    drive = DRIVES[cfg.drive](spec)
    printer(f"demo: map {spec.name!r}, drive {drive.name!r} ({drive.trajectory.length_m:.1f} m, "
            f"{drive.trajectory.duration_s:.0f} s), camera {camera.width_px}x{camera.height_px} @ {camera.rate_hz:g} Hz, "
            f"backends {', '.join(cfg.backends)}, {cfg.runs} run(s) each")
    logger = None
    rrd_path = out / "demo.rrd"
    results: dict[str, Any] = {"config": asdict(cfg), "camera": asdict(camera), "machine": machine_info(),
                               "drive": {"name": drive.name, "length_m": drive.trajectory.length_m,
                                         "duration_s": drive.trajectory.duration_s, "events_s": drive.events_s},
                               "runs": {}, "summary": {}}
    with World.from_spec(spec, camera=camera) as world:
        for bi, name in enumerate(cfg.backends):
            evs = []
            for r in range(cfg.runs):
                hub = None
                if cfg.rrd and r == 0:
                    from splam_filter.rerun_log import RerunLogger

                    if logger is None:
                        # RerunConfig's defaults: camera images at most 2 Hz, poses and map points at most 10 Hz
                        logger = RerunLogger(rrd_path, recording_id=f"demo-{spec.name}-{drive.name}")
                        logger.log_map(spec)
                        logger.log_camera(world.camera_model())
                    hub = EventHub()
                    logger.attach(hub)
                    if bi > 0:  # the ground-truth frames were logged with the first backend
                        hub = _without(hub, Kinds.SIM_FRAME)
                t0 = time.perf_counter()
                ev = run_drive_with_backend(world, drive, name, seed=cfg.seed + r, hub=hub)
                evs.append(ev)
                printer(f"  {name:9s} run {r + 1}: tracked {100 * ev.tracked_fraction:5.1f}% after init "
                        f"(init at frame {ev.init_frame}), ATE {ev.ate_rmse_m:.3f} m = {ev.ate_percent_of_path:.2f}% "
                        f"of {ev.path_length_m:.1f} m, {ev.track_fps:.0f} fps tracking, "
                        f"first failure: {ev.first_failure_reason or 'none'}"
                        f"{'' if ev.first_failure_time_s is None else f' at {ev.first_failure_time_s:.1f} s'} "
                        f"[{time.perf_counter() - t0:.0f} s wall]")
            results["runs"][name] = [e.as_dict() for e in evs]
            results["summary"][name] = {
                k: summarise([getattr(e, k) for e in evs])
                for k in ("tracked_fraction", "ate_rmse_m", "ate_percent_of_path", "track_fps", "wall_fps")
            }
    if logger is not None:
        logger.close()
        results["rrd"] = str(rrd_path)
    with open(out / "results.json", "w") as f:
        json.dump(results, f, indent=2, default=str)
    printer(f"results: {out / 'results.json'}" + (f", rerun log: {rrd_path} (open with: rerun {rrd_path})" if logger else ""))
    return results


class _FilteredHub(EventHub):
    """Forwards every event except those of one kind (used to log ground truth once)."""

    def __init__(self, inner: EventHub, drop_kind: str) -> None:
        super().__init__()
        self._inner, self._drop = inner, drop_kind

    def emit(self, kind: str, time_s: float = 0.0, **payload: Any) -> None:
        if kind != self._drop:
            self._inner.emit(kind, time_s, **payload)


def _without(hub: EventHub, kind: str) -> EventHub:
    return _FilteredHub(hub, kind)
