"""08 - Feed the closed-loop navigator from your own perception source instead of monocular SLAM.

``Navigator`` takes anything that implements :class:`~splam_filter.core.protocols.PerceptionSource`
(``feed(frame)``, ``perception()``, ``tracking_state``, ``pose_estimate()``): metric VIO, a stereo rig,
a real robot's localisation.  The source is fed :class:`~splam_filter.core.protocols.SensorFrame`
objects -- image, time, wheel odometry -- and never ground truth.

The source here is ``OdometryPriorMapSource``: it localises by WHEEL ODOMETRY alone and "sees" the points
of a PRIOR POINT CLOUD of the map (sampled once from the textured walls -- a stand-in for a map a user
built beforehand; none on the plain north wall) that fall in the camera's view from that pose.  No SLAM
runs and no ground truth is read.  It is not a real perception system: odometry drifts and the cloud
is exact.  It shows the interface, and that the filter's vetoes work from any source of points.

The stack is ``SlamSafetyFilter<Ruckig<Bernstein>>`` with the N3D scorer (a step is safe when at least
``--min-points`` cloud points stay in view at its end) on the ``training`` map's known grid.  Nothing
judges the source (deployment: nothing but the source is passed), so no perception failure can end the
run; pass ``splam_filter.loop.Perception(source, judge)`` to evaluate one.  From the ``walk_east`` start
the robot faces the plain north wall: the first step sees no cloud point and is vetoed, a recovery arc
turns it towards the textured walls, and it reaches the goal in about ten cycles.

    python examples/08_custom_perception_source.py [--task walk_east] [--max-cycles 25] [--min-points 15] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass, fields

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from splam_filter.bernstein import BernsteinPlanner  # noqa: E402
from splam_filter.core.filter import FilterConfig, SlamSafetyFilter  # noqa: E402
from splam_filter.core.protocols import PerceptionSource, SensorFrame  # noqa: E402
from splam_filter.core.scorers import N3DScorer  # noqa: E402
from splam_filter.core.types import CameraModel, Goal, PerceptionState, Pose2D, TrackingState  # noqa: E402
from splam_filter.planners.ruckig_param import RuckigTimeParametrizer  # noqa: E402
from splam_filter.sim.grid import map_to_grid  # noqa: E402
from splam_filter.sim.maps import get_task, load_map  # noqa: E402
from splam_filter.sim.mapspec import MapSpec  # noqa: E402
from splam_filter.sim.navigator import Navigator, NavigatorConfig, NavResult  # noqa: E402
from splam_filter.sim.robot import DiffDriveRobot  # noqa: E402
from splam_filter.sim.world import CameraConfig, World  # noqa: E402


def prior_point_cloud(spec: MapSpec, rng: np.random.Generator, per_m: float = 40.0) -> np.ndarray:
    """(N, 3) points on the map's textured walls (none on plain ones), 0-2 m high: the user's prior map."""
    parts = []
    for w in spec.walls:
        if w.texture.kind == "plain":
            continue
        n = int(w.length_m * per_m)
        a = rng.random(n)
        parts.append(np.column_stack([w.x0 + a * (w.x1 - w.x0), w.y0 + a * (w.y1 - w.y0), 2.0 * rng.random(n)]))
    return np.concatenate(parts)


class OdometryPriorMapSource:
    """A perception source from wheel odometry and a prior point cloud (module docstring): no SLAM, no ground truth."""

    def __init__(self, cloud_world: np.ndarray, camera: CameraModel, max_range_m: float = 8.0) -> None:
        self.cloud = np.asarray(cloud_world, dtype=float)
        self.camera = camera
        self.max_range_m = max_range_m
        self.odometry: Pose2D | None = None
        self.n_frames = 0

    def feed(self, frame: SensorFrame) -> None:
        self.odometry = frame.odometry  # the only state: where wheel odometry says the robot is
        self.n_frames += 1

    @property
    def tracking_state(self) -> TrackingState:
        return TrackingState.NOT_INITIALIZED if self.odometry is None else TrackingState.OK

    def pose_estimate(self) -> Pose2D | None:
        return self.odometry

    def perception(self) -> PerceptionState | None:
        if self.odometry is None:
            return None
        cam = self.camera
        T = self.odometry.world_from_base() @ cam.base_from_camera_matrix()
        pc = (self.cloud - T[:3, 3]) @ T[:3, :3]  # camera frame (OpenCV axes: z forward)
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cam.fx * pc[:, 0] / z + cam.cx
            v = cam.fy * pc[:, 1] / z + cam.cy
        seen = (z > 0.1) & (z < self.max_range_m) & (u >= 0) & (u < cam.width_px) & (v >= 0) & (v < cam.height_px)
        return PerceptionState(self.cloud[seen], T, cam)


@dataclass(frozen=True)
class Args:
    map: str = "training"
    task: str = "walk_east"
    max_cycles: int = 25
    min_points: float = 15.0
    seed: int = 0


def run(args: Args) -> tuple[NavResult, OdometryPriorMapSource]:
    spec = load_map(args.map)
    task = get_task(spec, args.task)
    rng = np.random.default_rng(args.seed)
    # the camera still renders every frame (the robot's camera exists); a small one keeps this fast
    with World.from_spec(spec, camera=CameraConfig(width_px=64, height_px=48)) as world:
        source = OdometryPriorMapSource(prior_point_cloud(spec, rng), world.camera_model())
        assert isinstance(source, PerceptionSource)  # the protocol is all the navigator needs
        gen = SlamSafetyFilter(RuckigTimeParametrizer(BernsteinPlanner()), N3DScorer(),
                               FilterConfig(threshold=args.min_points))
        cfg = NavigatorConfig(max_cycles=args.max_cycles, localization="slam",  # believe the source's pose
                              plan_time_budget_s=10.0)  # IPOPT on a loaded machine: time is not the point here
        nav = Navigator(DiffDriveRobot(world), gen, source, cfg, grid=map_to_grid(spec))
        print(f"{gen!r} fed by {type(source).__name__} on {spec.name}:{task.name} "
              f"(execute_m {nav.config.execute_m:g} m from the filter's step)")
        res = nav.run(Pose2D(task.start_x, task.start_y, task.start_yaw_rad),
                      Goal(task.goal_x, task.goal_y, task.goal_tolerance_m), rng)
    print(f"outcome  : {res.outcome.value} - {res.message}")
    print(f"cycles   : {res.cycles}, vetoes {res.n_vetoes}, frames fed to the source {source.n_frames}")
    print(f"driven   : {res.distance_m:.1f} m in {res.sim_time_s:.1f} s simulated; "
          f"{res.final_error_to_goal_m:.2f} m from the goal (true pose)")
    return res, source


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for f in fields(Args):
        ap.add_argument("--" + f.name.replace("_", "-"), type=type(f.default), default=f.default)
    ns = ap.parse_args(argv)
    run(Args(**{f.name: getattr(ns, f.name) for f in fields(Args)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
