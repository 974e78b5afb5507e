"""Logging runs to rerun ``.rrd`` files by subscribing to an :class:`EventHub`.

Algorithms never call this module; a run wires ``RerunLogger(path).attach(hub)``.
Entity paths and timelines are defined here, once (:class:`Paths`).
Open a file with ``rerun path/to/run.rrd``.
"""

from __future__ import annotations

import math
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from splam_filter.core.events import Event, EventHub, Kinds
from splam_filter.core.types import Pose2D, TrackingState, Trajectory

_TRACKING_COLOURS = {
    TrackingState.OK: (60, 200, 60),
    TrackingState.RELOCALIZED: (60, 120, 255),
    TrackingState.NOT_INITIALIZED: (200, 200, 60),
    TrackingState.LOST: (230, 50, 50),
}


class Paths:
    """Every entity path and timeline used in the logs."""

    TIMELINE_FRAME = "frame"
    TIMELINE_SIM = "sim_time"
    TIMELINE_EPISODE = "episode"
    TIMELINE_STEP = "training_step"
    LEARNING = "learning"
    WORLD = "world"
    MAP = "world/map"
    ROBOT_GT = "world/robot_gt"
    CAMERA = "world/robot_gt/camera"
    TRAJ_GT = "world/trajectory/ground_truth"
    TRAJ_ODOM = "world/trajectory/odometry"
    PLAN = "world/plan"
    CANDIDATES = "world/filter/candidates"
    CHOSEN = "world/filter/chosen"

    @staticmethod
    def slam(backend: str, what: str) -> str:
        return f"world/slam/{backend}/{what}"

    @staticmethod
    def metric(name: str) -> str:
        return f"metrics/{name}"


def _rr():
    import rerun as rr

    return rr


class RerunLogger:
    """Writes one run to an ``.rrd`` file.  Flushes every ``flush_every`` frames so a killed run stays readable."""

    def __init__(
        self,
        path: str | Path,
        *,
        app_id: str = "splam_filter",
        recording_id: str | None = None,
        image_every: int = 1,
        flush_every: int = 60,
    ) -> None:
        rr = _rr()
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(app_id, recording_id=recording_id or str(uuid.uuid4()))
        self.rec.set_sinks(rr.FileSink(str(self.path)))
        self.image_every = max(1, int(image_every))
        self.flush_every = max(1, int(flush_every))
        self._gt: list[np.ndarray] = []
        self._odom: list[np.ndarray] = []
        self._slam: dict[str, list[np.ndarray]] = {}
        self._episode = 0
        self._training_step = 0
        self._steps_xy: list[list[float]] = []
        self._unsubscribe: list[Any] = []
        self._frames = 0
        self.rec.log(Paths.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    # ---------------------------------------------------------------- wiring
    def attach(self, hub: EventHub, prefix: str = "") -> "RerunLogger":
        """Log the events of ``hub`` whose kind starts with ``prefix`` (all by default; e.g. ``"learning."``
        keeps a long training run's log to its per-step and per-episode figures)."""
        self._unsubscribe.append(hub.subscribe(self.on_event, prefix))
        return self

    def __enter__(self) -> "RerunLogger":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for u in self._unsubscribe:
            u()
        self._unsubscribe.clear()
        self.rec.flush()
        self.rec.disconnect()

    # --------------------------------------------------------------- static
    def log_map(self, spec) -> None:
        """Walls and boxes of a :class:`~splam_filter.sim.mapspec.MapSpec` as static 3D boxes."""
        rr = _rr()
        colours = {"rich": (80, 170, 80), "sparse": (220, 150, 60), "plain": (160, 160, 160), "image": (80, 120, 220)}
        centres, halves, rots, cols = [], [], [], []
        for w in spec.walls:
            length = math.hypot(w.x1 - w.x0, w.y1 - w.y0)
            centres.append(((w.x0 + w.x1) / 2, (w.y0 + w.y1) / 2, w.height_m / 2))
            halves.append((length / 2, w.thickness_m / 2, w.height_m / 2))
            rots.append(rr.RotationAxisAngle(axis=(0, 0, 1), radians=math.atan2(w.y1 - w.y0, w.x1 - w.x0)))
            cols.append(colours.get(w.texture.kind, (200, 200, 200)))
        for b in spec.boxes:
            centres.append((b.x, b.y, b.height_m / 2))
            halves.append((b.size_x_m / 2, b.size_y_m / 2, b.height_m / 2))
            rots.append(rr.RotationAxisAngle(axis=(0, 0, 1), radians=b.yaw_rad))
            cols.append(colours.get(b.texture.kind, (200, 200, 200)))
        if centres:
            self.rec.log(
                Paths.MAP,
                rr.Boxes3D(centers=centres, half_sizes=halves, quaternions=None, rotation_axis_angles=rots, colors=cols,
                           fill_mode="solid"),
                static=True,
            )
        for task in spec.tasks:
            self.rec.log(
                f"world/tasks/{task.name}",
                rr.Points3D([(task.start_x, task.start_y, 0.02), (task.goal_x, task.goal_y, 0.02)],
                            colors=[(0, 0, 255), (0, 200, 0)], radii=[0.08, task.goal_tolerance_m],
                            labels=[f"{task.name}: S", f"{task.name}: G"]),
                static=True,
            )

    def log_camera(self, camera) -> None:
        """Static pinhole of a :class:`~splam_filter.core.types.CameraModel`."""
        rr = _rr()
        self.rec.log(
            Paths.CAMERA,
            rr.Pinhole(image_from_camera=camera.K, width=camera.width_px, height=camera.height_px,
                       camera_xyz=rr.ViewCoordinates.RDF),
            static=True,
        )

    # --------------------------------------------------------------- events
    def on_event(self, ev: Event) -> None:
        handler = {
            Kinds.SIM_FRAME: self._sim_frame,
            Kinds.SLAM_FRAME: self._slam_frame,
            Kinds.PLAN: self._plan,
            Kinds.FILTER_DECISION: self._decision,
            Kinds.METRIC: self._metric,
            Kinds.TEXT: self._text,
            Kinds.LEARNING_STEP: self._learning_step,
            Kinds.LEARNING_EPISODE: self._learning_episode,
        }.get(ev.kind)
        if handler is not None:
            handler(ev)

    def _time(self, ev: Event) -> None:
        if "frame_index" in ev.payload:
            self.rec.set_time(Paths.TIMELINE_FRAME, sequence=int(ev.payload["frame_index"]))
        self.rec.set_time(Paths.TIMELINE_SIM, duration=float(ev.time_s))

    def _sim_frame(self, ev: Event) -> None:
        rr = _rr()
        self._time(ev)
        p = ev.payload
        T = np.asarray(p["gt_world_from_camera"], dtype=float)
        gt: Pose2D = p["gt_pose"]
        self.rec.log(Paths.ROBOT_GT, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        self._gt.append([gt.x, gt.y, 0.01])
        self.rec.log(Paths.TRAJ_GT, rr.LineStrips3D([self._gt], colors=[(0, 0, 0)]))
        odom: Pose2D | None = p.get("odom_pose")
        if odom is not None:
            self._odom.append([odom.x, odom.y, 0.01])
            self.rec.log(Paths.TRAJ_ODOM, rr.LineStrips3D([self._odom], colors=[(150, 100, 0)]))
        img = p.get("image")
        i = int(p.get("frame_index", self._frames))
        if img is not None and i % self.image_every == 0:
            self.rec.log(Paths.CAMERA, rr.Image(img).compress(jpeg_quality=80))
        self._frames += 1
        if self._frames % self.flush_every == 0:
            self.rec.flush()

    def _slam_frame(self, ev: Event) -> None:
        rr = _rr()
        self._time(ev)
        p = ev.payload
        backend = str(p["backend"])
        state: TrackingState = p["tracking"]
        self.rec.log(Paths.metric(f"{backend}/tracking_ok"), rr.Scalars(1.0 if state in (TrackingState.OK, TrackingState.RELOCALIZED) else 0.0))
        T = p.get("world_from_camera")
        if T is not None:
            T = np.asarray(T, dtype=float)
            self._slam.setdefault(backend, []).append(T[:3, 3].copy())
            self.rec.log(Paths.slam(backend, "trajectory"), rr.LineStrips3D([self._slam[backend]], colors=[_TRACKING_COLOURS[state]]))
        pts = p.get("points_world")
        if pts is not None:
            pts = np.asarray(pts, dtype=float).reshape(-1, 3)
            self.rec.log(Paths.slam(backend, "points"), rr.Points3D(pts, radii=0.02, colors=[_TRACKING_COLOURS[state]]))

    def _plan(self, ev: Event) -> None:
        rr = _rr()
        self._time(ev)
        traj: Trajectory = ev.payload["trajectory"]
        xyz = np.column_stack([traj.poses[:, :2], np.full(len(traj), 0.03)])
        self.rec.log(Paths.PLAN, rr.LineStrips3D([xyz], colors=[(0, 160, 255)]))

    def _decision(self, ev: Event) -> None:
        rr = _rr()
        self._time(ev)
        d = ev.payload["decision"]
        strips, colours = [], []
        for c in getattr(d, "candidates", ()) or ():
            tr = getattr(c, "trajectory", None)
            if tr is None:
                continue
            strips.append(np.column_stack([tr.poses[:, :2], np.full(len(tr), 0.04)]))
            colours.append((0, 200, 0) if getattr(c, "safe", False) else (230, 40, 40))
        if strips:
            self.rec.log(Paths.CANDIDATES, rr.LineStrips3D(strips, colors=colours))
        score = getattr(d, "score", None)
        if score is not None and np.isfinite(score):
            self.rec.log(Paths.metric("filter/step_score"), rr.Scalars(float(score)))
        verdict = getattr(d, "verdict", None)
        self.rec.log("log/filter", rr.TextLog(f"filter: {getattr(verdict, 'name', verdict)} score={score}"))

    def _metric(self, ev: Event) -> None:
        rr = _rr()
        self._time(ev)
        self.rec.log(Paths.metric(str(ev.payload["name"])), rr.Scalars(float(ev.payload["value"])))

    def _learning_time(self) -> None:
        self.rec.set_time(Paths.TIMELINE_EPISODE, sequence=self._episode)
        self.rec.set_time(Paths.TIMELINE_STEP, sequence=self._training_step)

    def _learning_step(self, ev: Event) -> None:
        rr = _rr()
        p = ev.payload
        self._training_step += 1
        self._learning_time()
        for name in ("reward", "n3d"):
            if name in p:
                self.rec.log(f"{Paths.LEARNING}/step/{name}", rr.Scalars(float(p[name])))
        if "dtheta_rad" in p:
            self.rec.log(f"{Paths.LEARNING}/step/dtheta_deg", rr.Scalars(math.degrees(float(p["dtheta_rad"]))))
        pose = p.get("pose")
        if isinstance(pose, Pose2D):
            self._steps_xy.append([pose.x, pose.y, 0.01])
            self.rec.log(f"{Paths.WORLD}/learning/odometry", rr.LineStrips3D([self._steps_xy], colors=[(150, 100, 0)]))

    def _learning_episode(self, ev: Event) -> None:
        rr = _rr()
        p = ev.payload
        self._learning_time()
        self.rec.log(f"{Paths.LEARNING}/episode/steps", rr.Scalars(float(p.get("steps", 0))))
        self.rec.log(f"{Paths.LEARNING}/episode/return", rr.Scalars(float(p.get("return_", 0.0))))
        end = p.get("termination") or p.get("truncation")
        self.rec.log("log/learning", rr.TextLog(f"episode {self._episode}: {p.get('steps')} steps, ended by {end} "
                                                 f"({p.get('reason')})", level="INFO"))
        self._episode += 1
        self._steps_xy = []

    def _text(self, ev: Event) -> None:
        rr = _rr()
        self._time(ev)
        level = {"warn": "WARN", "error": "ERROR"}.get(ev.payload.get("level", "info"), "INFO")
        self.rec.log("log/run", rr.TextLog(str(ev.payload["text"]), level=level))
