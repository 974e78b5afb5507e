"""Logging runs to rerun ``.rrd`` files by subscribing to an :class:`EventHub`.

Algorithms never call this module; a run wires ``RerunLogger(path).attach(hub)``.
Entity paths and timelines are defined here, once (:class:`Paths`); what is logged
and how often is a :class:`RerunConfig`.  Every file carries a default blueprint
(:func:`run_blueprint`; :func:`learning_blueprint` for a training log attached with
``prefix="learning."``), so the viewer opens on a useful layout: a top-down and a
free 3D view of the world (map, ground-truth, odometry and SLAM trajectories, SLAM map
points, the planned path, every checked step coloured by the filter's verdict and
labelled with its Q value, the recovery candidates safe / unsafe and the chosen one),
the camera image with the tracked keypoints, and SLAM state, N3D and Q as time series,
on the ``sim_time`` timeline.  Open a file with :func:`view` or ``rerun path/to/run.rrd``.

Size: camera images dominate.  ``examples/05_closed_loop_navigation.py --stack bernstein
--max-cycles 6 --rrd x.rrd`` (training room, fast profile 320x240 @ 30 Hz, own SLAM; the run
ends on a SLAM failure after 8.4 s simulated, 252 frames) wrote 7.9 MB (7 876 746 B) when every
frame's image was logged (JPEG 80), every frame's pose and the whole trajectories were re-sent
each frame in small chunks; with the :class:`RerunConfig` defaults (images at most 2 Hz, JPEG 75,
map points and poses at most 10 Hz, trajectories in pieces, 2 s chunks) it writes 0.96 MB
(959 225 B), about 115 kB per simulated second at 320x240.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError, ViewerNotFoundError
from splam_filter.core.events import Event, EventHub, Kinds
from splam_filter.core.types import Pose2D, TrackingState, Trajectory

_TRACKING_COLOURS = {
    TrackingState.OK: (60, 200, 60),
    TrackingState.RELOCALIZED: (60, 120, 255),
    TrackingState.NOT_INITIALIZED: (200, 200, 60),
    TrackingState.LOST: (230, 50, 50),
}
#: the SLAM state as a number for the time series (higher is better)
TRACKING_LEVEL = {TrackingState.LOST: 0.0, TrackingState.NOT_INITIALIZED: 1.0, TrackingState.RELOCALIZED: 2.0,
                  TrackingState.OK: 3.0}
#: colours of the filter's verdicts (keyed by ``Verdict.value``)
VERDICT_COLOURS = {"safe": (40, 180, 40), "vetoed_recovered": (240, 140, 0), "vetoed_no_safe": (220, 30, 30),
                   "unscored": (150, 150, 150)}
_SAFE_CANDIDATE = (90, 200, 90)
_UNSAFE_CANDIDATE = (230, 80, 80)
_CHOSEN = (30, 90, 255)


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
    CAMERA = "world/robot_gt/camera"  # Pinhole + Image (the true camera pose)
    KEYPOINTS = "world/robot_gt/camera/keypoints"  # SLAM's tracked map points projected into the image
    TRAJ_GT = "world/trajectory/ground_truth"  # a polyline sent in pieces: children 0000, 0001, ...
    TRAJ_ODOM = "world/trajectory/odometry"
    PLAN = "world/plan"
    GOAL_ADJUSTED = "world/plan/goal_adjusted"
    STEP = "world/filter/step"  # the step the filter checked last, coloured by verdict, labelled with Q
    STEPS = "world/filter/steps"  # every checked step (children 0000, 0001, ...), coloured by verdict
    CANDIDATES = "world/filter/candidates"  # recovery candidates: green safe, red unsafe
    CHOSEN = "world/filter/chosen"  # the chosen recovery arc, labelled with its Q
    Q = "metrics/filter/q"  # the checked step's score (the Q value with a Q-table scorer)
    Q_THRESHOLD = "metrics/filter/threshold"
    N3D = "metrics/filter/n3d"
    LOG_FILTER = "log/filter"
    LOG_RUN = "log/run"
    LOG_LEARNING = "log/learning"

    @staticmethod
    def slam(backend: str, what: str) -> str:
        return f"world/slam/{backend}/{what}"

    @staticmethod
    def slam_metric(backend: str, what: str) -> str:
        """``state`` (:data:`TRACKING_LEVEL`: 3 OK, 2 relocalised, 1 not initialised, 0 lost) or ``tracked_points``."""
        return f"metrics/slam/{backend}/{what}"

    @staticmethod
    def metric(name: str) -> str:
        return f"metrics/{name}"


@dataclass(frozen=True)
class RerunConfig:
    """What :class:`RerunLogger` writes, and how often (sim time).

    * ``image_every``: log the camera image of every k-th frame (1), and
    * ``image_max_hz``: at most this often (2 Hz; None: every ``image_every``-th frame).  The keypoints are
      logged with the images.  ``jpeg_quality``: 75.
    * ``points_max_hz``: SLAM map points at most this often (10 Hz; None: every frame).
    * ``pose_max_hz``: the robot's pose, the trajectories and the SLAM time series at most this often
      (10 Hz; None: every frame); a change of SLAM state is always logged at its frame.
    * ``trajectory_piece``: points per logged piece of a trajectory polyline (64): each frame sends the
      current piece only, so the file grows linearly with the run, not quadratically.
    * ``flush_every``: flush every k frames so a killed run stays readable (60).
    * ``blueprint``: write the default blueprint (True).

    Measured with these defaults (``examples/05_closed_loop_navigation.py --stack bernstein --max-cycles 6
    --rrd x.rrd``: 8.4 s simulated, 252 frames of 320x240, own SLAM): 0.96 MB, against 7.9 MB before (every
    image, every pose, whole trajectories every frame): about 115 kB per simulated second at 320x240.
    """

    image_every: int = 1
    image_max_hz: float | None = 2.0
    jpeg_quality: int = 75
    points_max_hz: float | None = 10.0
    pose_max_hz: float | None = 10.0
    trajectory_piece: int = 64
    flush_every: int = 60
    blueprint: bool = True

    def __post_init__(self) -> None:
        for name in ("image_every", "trajectory_piece", "flush_every"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"RerunConfig.{name} must be an integer >= 1, got {v!r}")
        if self.trajectory_piece < 2:
            raise ConfigError("RerunConfig.trajectory_piece must be >= 2")
        for name in ("image_max_hz", "points_max_hz", "pose_max_hz"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"RerunConfig.{name} must be None or a number > 0, got {v!r}")
        if isinstance(self.jpeg_quality, bool) or not isinstance(self.jpeg_quality, int) or not 1 <= self.jpeg_quality <= 100:
            raise ConfigError(f"RerunConfig.jpeg_quality must be an integer within 1..100, got {self.jpeg_quality!r}")


def _rr():
    import rerun as rr

    return rr


def run_blueprint(extent_xy: tuple[float, float, float, float] | None = None):
    """The default layout of a run: world views left (a top-down one, over ``extent_xy`` = (x0, x1, y0, y1) m
    when known, and a free 3D one), the camera and the time series right, on the ``sim_time`` timeline."""
    import rerun.blueprint as rrb

    eye = None
    if extent_xy is not None:
        x0, x1, y0, y1 = extent_xy
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        eye = rrb.EyeControls3D(position=(cx, cy - 0.01, 1.3 * max(x1 - x0, y1 - y0)), look_target=(cx, cy, 0.0),
                                eye_up=(0.0, 1.0, 0.0))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(
                rrb.Spatial3DView(origin=Paths.WORLD, name="World (top-down)", eye_controls=eye),
                rrb.Spatial3DView(origin=Paths.WORLD, name="World 3D"),
            ),
            rrb.Vertical(
                rrb.Spatial2DView(origin=Paths.CAMERA, name="Camera + tracked keypoints"),
                rrb.TimeSeriesView(origin="metrics/slam", name="SLAM state (3 OK, 2 reloc., 1 not init., 0 lost)"),
                rrb.TimeSeriesView(origin="metrics/filter", contents=["/" + Paths.N3D], name="N3D of the checked step"),
                rrb.TimeSeriesView(origin="metrics/filter", contents=["/" + Paths.Q, "/" + Paths.Q_THRESHOLD],
                                   name="Q of the checked step and threshold"),
                rrb.TextLogView(origin="log", name="Log"),
                row_shares=[3, 1, 1, 1, 1],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=Paths.TIMELINE_SIM),
        collapse_panels=False,
    )


def learning_blueprint():
    """The default layout of a training log (``attach(hub, prefix="learning.")``)."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin=Paths.WORLD, name="Odometry of the episode"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin=f"{Paths.LEARNING}/step", name="Per step: reward, N3D, heading change"),
                rrb.TimeSeriesView(origin=f"{Paths.LEARNING}/episode", name="Per episode: steps, return"),
                rrb.TextLogView(origin="log", name="Log"),
            ),
        ),
        rrb.TimePanel(timeline=Paths.TIMELINE_STEP),
        collapse_panels=False,
    )


def find_viewer() -> str | None:
    """The ``rerun`` executable: on PATH, or next to this Python (a virtual environment's ``bin``)."""
    exe = shutil.which("rerun")
    if exe:
        return exe
    local = Path(sys.executable).parent / "rerun"
    return str(local) if local.exists() else None


def view(path: str | Path, *, wait: bool = False) -> subprocess.Popen:
    """Open ``path`` (an ``.rrd``) in the rerun viewer; returns the viewer process (``wait``: until it exits).

    Raises :class:`~splam_filter.core.errors.ViewerNotFoundError` (how to install it) when the ``rerun``
    executable is missing, :class:`~splam_filter.core.errors.InvalidInputError` when the file does not exist.
    """
    p = Path(path)
    if not p.is_file():
        raise InvalidInputError(f"no rerun recording at {p}; write one with RerunLogger (e.g. example 05's --rrd)")
    exe = find_viewer()
    if exe is None:
        raise ViewerNotFoundError(f"PATH and {Path(sys.executable).parent}")
    proc = subprocess.Popen([exe, str(p)])
    if wait:
        proc.wait()
    return proc


@dataclass(frozen=True)
class RrdContents:
    """What :func:`inspect_rrd` read back from a file: ``entities`` (recording entity paths, no leading ``/``),
    ``timelines``, ``rows`` (entity path -> {component column: rows}), ``views`` (the blueprint's views as
    (class, display name, origin)), ``time_panel_timeline`` (the blueprint's timeline, or None),
    ``n_blueprints`` (blueprint stores in the file)."""

    entities: frozenset[str]
    timelines: frozenset[str]
    rows: dict[str, dict[str, int]]
    views: tuple[tuple[str, str, str], ...]
    time_panel_timeline: str | None
    n_blueprints: int


def _first(batch, column: str):
    v = batch.column(column).to_pylist()[0]
    while isinstance(v, list) and v:
        v = v[0]
    return v


def inspect_rrd(path: str | Path) -> RrdContents:
    """Read an ``.rrd`` back with rerun's API (:class:`rerun.chunk.RrdReader`): its recording's entities,
    timelines and rows per component, and its blueprint's views and timeline."""
    from rerun.chunk import RrdReader

    reader = RrdReader(Path(path))
    entities: set[str] = set()
    timelines: set[str] = set()
    rows: dict[str, dict[str, int]] = {}
    for store in reader.recordings():
        for c in reader.stream(store=store):
            e = str(c.entity_path).lstrip("/")
            entities.add(e)
            timelines.update(c.timeline_names)
            b = c.to_record_batch()
            comp = rows.setdefault(e, {})
            for name in b.schema.names:
                if ":" in name:
                    comp[name] = comp.get(name, 0) + int(c.num_rows)
    views: list[tuple[str, str, str]] = []
    timeline = None
    blueprints = reader.blueprints()
    for store in blueprints:
        for c in reader.stream(store=store):
            b = c.to_record_batch()
            names = set(b.schema.names)
            if "ViewBlueprint:class_identifier" in names:
                views.append((str(_first(b, "ViewBlueprint:class_identifier")),
                              str(_first(b, "ViewBlueprint:display_name") if "ViewBlueprint:display_name" in names else ""),
                              str(_first(b, "ViewBlueprint:space_origin") if "ViewBlueprint:space_origin" in names else "")))
            if "TimePanelBlueprint:timeline" in names:
                timeline = str(_first(b, "TimePanelBlueprint:timeline"))
    return RrdContents(frozenset(entities), frozenset(timelines), rows, tuple(sorted(views)), timeline, len(blueprints))


def _due(now_s: float, last_s: float, max_hz: float | None) -> bool:
    """At most ``max_hz`` (None: always), in sim time."""
    return max_hz is None or now_s - last_s >= 1.0 / max_hz - 1e-9


class _Polyline:
    """A growing polyline sent in pieces of at most ``piece`` points (children ``0000``, ``0001``, ...)."""

    def __init__(self, path: str, piece: int) -> None:
        self.path, self.piece, self.k = path, piece, 0
        self.pts: list[list[float]] = []

    def add(self, xyz) -> tuple[str, list[list[float]]]:
        self.pts.append([float(v) for v in xyz])
        if len(self.pts) > self.piece:  # start the next piece at the last point of this one: no gap
            self.k += 1
            self.pts = self.pts[-2:]
        return f"{self.path}/{self.k:04d}", self.pts


def _step_xyz(d, z: float) -> np.ndarray | None:
    """The checked step of a decision as (n, 3) points: the first ``step.length_m`` of ``d.checked``."""
    tr = getattr(d, "checked", None)
    step = getattr(d, "step", None)
    if tr is None or step is None:
        return None
    s = tr.arc_length_m()
    n = int(np.searchsorted(s, float(step.length_m) - 1e-9, side="left")) + 1
    xy = np.asarray(tr.poses[: max(2, min(n, len(tr))), :2], dtype=float)
    end = step.end_pose
    xy = np.vstack([xy, [end.x, end.y]]) if np.hypot(*(xy[-1] - (end.x, end.y))) > 1e-6 else xy
    return np.column_stack([xy, np.full(len(xy), z)])


class RerunLogger:
    """Writes one run to an ``.rrd`` file (:class:`RerunConfig`; ``image_every`` / ``flush_every`` override it).

    Flushes every ``flush_every`` frames so a killed run stays readable.  The default blueprint is written
    once, at the first :meth:`log_map` (the top-down view then frames the map), event or :meth:`close`.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        app_id: str = "splam_filter",
        recording_id: str | None = None,
        config: RerunConfig | None = None,
        image_every: int | None = None,
        flush_every: int | None = None,
    ) -> None:
        if config is not None and not isinstance(config, RerunConfig):
            raise TypeError(f"config must be a RerunConfig, got {type(config).__name__}")
        cfg = config or RerunConfig()
        if image_every is not None or flush_every is not None:
            import dataclasses

            cfg = dataclasses.replace(cfg, image_every=cfg.image_every if image_every is None else int(image_every),
                                      flush_every=cfg.flush_every if flush_every is None else int(flush_every))
        self.config = cfg
        rr = _rr()
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # large chunks (one per entity and flush): per-chunk overhead, not data, dominated small per-frame logs
        self.rec = rr.RecordingStream(app_id, recording_id=recording_id or str(uuid.uuid4()),
                                      batcher_config=rr.ChunkBatcherConfig(flush_tick=2.0, flush_num_bytes=8 << 20))
        self.rec.set_sinks(rr.FileSink(str(self.path)))
        self.image_every = cfg.image_every
        self.flush_every = cfg.flush_every
        self._gt = _Polyline(Paths.TRAJ_GT, cfg.trajectory_piece)
        self._odom = _Polyline(Paths.TRAJ_ODOM, cfg.trajectory_piece)
        self._slam: dict[str, _Polyline] = {}
        self._episode = 0
        self._training_step = 0
        self._steps_xy: list[list[float]] = []
        self._unsubscribe: list[Any] = []
        self._frames = 0
        self._now_s: float | None = None  # sim time of the last frame (planner events are logged at it)
        self._frame_index: int | None = None
        self._last_image_s = -math.inf
        self._image_frame: int | None = None  # frame index whose image was logged last
        self._kp_frame: int | None = None  # frame index whose keypoints were logged last
        self._last_points_s: dict[str, float] = {}
        self._last_pose_s = -math.inf
        self._last_slam_s: dict[str, float] = {}
        self._last_state: dict[str, TrackingState] = {}
        self._n_checked = 0
        self._camera = None
        self._layout = "run"
        self._blueprint_sent = not cfg.blueprint
        self.rec.log(Paths.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    # ---------------------------------------------------------------- wiring
    def attach(self, hub: EventHub, prefix: str = "") -> "RerunLogger":
        """Log the events of ``hub`` whose kind starts with ``prefix`` (all by default; e.g. ``"learning."``
        keeps a long training run's log to its per-step and per-episode figures, with the learning layout)."""
        if prefix.startswith("learning"):
            self._layout = "learning"
        self._unsubscribe.append(hub.subscribe(self.on_event, prefix))
        return self

    def send_blueprint(self, extent_xy: tuple[float, float, float, float] | None = None) -> None:
        """Write the default blueprint now (once; later calls do nothing)."""
        if self._blueprint_sent:
            return
        self._blueprint_sent = True
        bp = learning_blueprint() if self._layout == "learning" else run_blueprint(extent_xy)
        self.rec.send_blueprint(bp, make_active=True, make_default=True)

    def __enter__(self) -> "RerunLogger":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for u in self._unsubscribe:
            u()
        self._unsubscribe.clear()
        self.send_blueprint()
        self.rec.flush()
        self.rec.disconnect()

    # --------------------------------------------------------------- static
    def log_map(self, spec) -> None:
        """Walls and boxes of a :class:`~splam_filter.sim.mapspec.MapSpec` as static 3D boxes (and the tasks'
        starts and goals); writes the blueprint with the top-down view over the map if not written yet."""
        rr = _rr()
        self.send_blueprint((0.0, float(spec.size_x_m), 0.0, float(spec.size_y_m)))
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
        """Static pinhole of a :class:`~splam_filter.core.types.CameraModel` (also used to draw the keypoints)."""
        rr = _rr()
        self._camera = camera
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
            Kinds.PLAN_GOAL_ADJUSTED: self._goal_adjusted,
            Kinds.FILTER_DECISION: self._decision,
            Kinds.FILTER_REPLAN_FAILED: self._replan_failed,
            Kinds.METRIC: self._metric,
            Kinds.TEXT: self._text,
            Kinds.LEARNING_STEP: self._learning_step,
            Kinds.LEARNING_EPISODE: self._learning_episode,
        }.get(ev.kind)
        if handler is not None:
            if not self._blueprint_sent:
                self.send_blueprint()
            handler(ev)

    def _time(self, ev: Event) -> None:
        if "frame_index" in ev.payload:
            self._frame_index = int(ev.payload["frame_index"])
            self.rec.set_time(Paths.TIMELINE_FRAME, sequence=self._frame_index)
        self.rec.set_time(Paths.TIMELINE_SIM, duration=float(ev.time_s))

    def _planner_time(self, ev: Event) -> None:
        """Planner events carry their trajectory's own clock: log them at the sim time of the last frame."""
        if self._now_s is None:
            self.rec.set_time(Paths.TIMELINE_SIM, duration=float(ev.time_s))
            return
        self.rec.set_time(Paths.TIMELINE_SIM, duration=self._now_s)
        if self._frame_index is not None:
            self.rec.set_time(Paths.TIMELINE_FRAME, sequence=self._frame_index)

    def _sim_frame(self, ev: Event) -> None:
        rr = _rr()
        cfg = self.config
        self._time(ev)
        self._now_s = float(ev.time_s)
        p = ev.payload
        img = p.get("image")
        i = int(p.get("frame_index", self._frames))
        image_due = (img is not None and i % cfg.image_every == 0 and _due(self._now_s, self._last_image_s,
                                                                             cfg.image_max_hz))
        if image_due or _due(self._now_s, self._last_pose_s, cfg.pose_max_hz):  # the camera pose with every image
            self._last_pose_s = self._now_s
            T = np.asarray(p["gt_world_from_camera"], dtype=float)
            gt: Pose2D = p["gt_pose"]
            self.rec.log(Paths.ROBOT_GT, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
            path, pts = self._gt.add((gt.x, gt.y, 0.01))
            self.rec.log(path, rr.LineStrips3D([pts], colors=[(0, 0, 0)]))
            odom: Pose2D | None = p.get("odom_pose")
            if odom is not None:
                path, pts = self._odom.add((odom.x, odom.y, 0.01))
                self.rec.log(path, rr.LineStrips3D([pts], colors=[(150, 100, 0)]))
        if image_due:
            self.rec.log(Paths.CAMERA, rr.Image(img).compress(jpeg_quality=cfg.jpeg_quality))
            self._last_image_s = self._now_s
            self._image_frame = i
        self._frames += 1
        if self._frames % cfg.flush_every == 0:
            self.rec.flush()

    def _keypoints(self, pts_world: np.ndarray, world_from_camera: np.ndarray):
        """(M, 2) pixels of the tracked map points seen from SLAM's camera pose (the same frame as the points)."""
        cam = self._camera
        R, t = world_from_camera[:3, :3], world_from_camera[:3, 3]
        pc = (pts_world - t) @ R  # camera_from_world applied: R^T (p - t)
        front = pc[:, 2] > 1e-6
        pc = pc[front]
        K = np.asarray(cam.K, dtype=float)
        uv = np.column_stack([K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2], K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]])
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < cam.width_px) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height_px)
        return uv[inside]

    def _slam_frame(self, ev: Event) -> None:
        rr = _rr()
        cfg = self.config
        self._time(ev)
        self._now_s = float(ev.time_s)
        p = ev.payload
        backend = str(p["backend"])
        state: TrackingState = p["tracking"]
        T = p.get("world_from_camera")
        pts = p.get("points_world")
        pts = None if pts is None else np.asarray(pts, dtype=float).reshape(-1, 3)
        due = _due(self._now_s, self._last_slam_s.get(backend, -math.inf), cfg.pose_max_hz)
        if due or self._last_state.get(backend) is not state:
            self._last_slam_s[backend] = self._now_s
            self._last_state[backend] = state
            self.rec.log(Paths.slam_metric(backend, "state"), rr.Scalars(TRACKING_LEVEL.get(state, 0.0)))
            self.rec.log(Paths.slam_metric(backend, "tracked_points"),
                         rr.Scalars(0.0 if pts is None else float(len(pts))))
        if T is not None:
            T = np.asarray(T, dtype=float)
        if T is not None and due:
            line = self._slam.setdefault(backend, _Polyline(Paths.slam(backend, "trajectory"), cfg.trajectory_piece))
            path, xyz = line.add(T[:3, 3])
            self.rec.log(path, rr.LineStrips3D([xyz], colors=[_TRACKING_COLOURS[state]]))
        if pts is not None:
            if _due(self._now_s, self._last_points_s.get(backend, -math.inf), cfg.points_max_hz):
                self._last_points_s[backend] = self._now_s
                self.rec.log(Paths.slam(backend, "points"), rr.Points3D(pts, radii=0.02, colors=[_TRACKING_COLOURS[state]]))
        frame = p.get("frame_index")
        if (self._camera is not None and frame is not None and int(frame) == self._image_frame
                and not self._slam_keypoints_logged(backend, int(frame))):
            uv = self._keypoints(pts, T) if (pts is not None and T is not None and len(pts)) else np.zeros((0, 2))
            self.rec.log(Paths.KEYPOINTS, rr.Points2D(uv, radii=2.0, colors=[_TRACKING_COLOURS[state]]))

    def _slam_keypoints_logged(self, backend: str, frame: int) -> bool:
        """Keypoints are drawn for the first backend that reports on an imaged frame (one overlay per image)."""
        if self._kp_frame == frame:
            return True
        self._kp_frame = frame
        return False

    def _plan(self, ev: Event) -> None:
        rr = _rr()
        self._time(ev)
        traj: Trajectory = ev.payload["trajectory"]
        xyz = np.column_stack([traj.poses[:, :2], np.full(len(traj), 0.03)])
        self.rec.log(Paths.PLAN, rr.LineStrips3D([xyz], colors=[(0, 160, 255)]))

    def _goal_adjusted(self, ev: Event) -> None:
        rr = _rr()
        self._planner_time(ev)
        p = ev.payload
        a, o = p["adjusted"], p["original"]
        self.rec.log(Paths.GOAL_ADJUSTED, rr.Points3D([(o.x, o.y, 0.05), (a.x, a.y, 0.05)], colors=[(220, 30, 30),
                     (30, 200, 30)], radii=[0.05, 0.05], labels=["goal (in collision)", "planned-to goal"]))
        self.rec.log(Paths.LOG_RUN, rr.TextLog(f"goal moved {p['distance_m']:.2f} m to the nearest free cell "
                                               f"({a.x:.2f}, {a.y:.2f}): {p['reason']}", level="WARN"))

    def _decision(self, ev: Event) -> None:
        rr = _rr()
        self._planner_time(ev)
        d = ev.payload["decision"]
        verdict = getattr(getattr(d, "verdict", None), "value", str(getattr(d, "verdict", "")))
        colour = VERDICT_COLOURS.get(verdict, (200, 200, 200))
        score = getattr(d, "score", None)
        threshold = getattr(d, "threshold", None)
        step = getattr(d, "step", None)
        q = "" if score is None else f" Q={score:.3g}"
        label = f"{verdict}{q}" + ("" if step is None else f" N3D={step.n3d}")
        xyz = _step_xyz(d, 0.05)
        if xyz is not None:
            strip = rr.LineStrips3D([xyz], colors=[colour], radii=0.025, labels=[label])
            self.rec.log(Paths.STEP, strip)
            self.rec.log(f"{Paths.STEPS}/{self._n_checked:04d}", rr.LineStrips3D([xyz], colors=[colour], radii=0.015))
            self._n_checked += 1
        if score is not None and np.isfinite(score):
            self.rec.log(Paths.Q, rr.Scalars(float(score)))
        if threshold is not None and np.isfinite(threshold):
            self.rec.log(Paths.Q_THRESHOLD, rr.Scalars(float(threshold)))
        if step is not None:
            self.rec.log(Paths.N3D, rr.Scalars(float(step.n3d)))
        strips, colours = [], []
        chosen_index = getattr(d, "chosen_index", None)
        for c in getattr(d, "candidates", ()) or ():
            tr = getattr(c, "trajectory", None)
            if tr is None:
                continue
            strips.append(np.column_stack([tr.poses[:, :2], np.full(len(tr), 0.04)]))
            colours.append(_SAFE_CANDIDATE if getattr(c, "safe", False) else _UNSAFE_CANDIDATE)
        if strips:
            self.rec.log(Paths.CANDIDATES, rr.LineStrips3D(strips, colors=colours, radii=0.008))
        else:
            self.rec.log(Paths.CANDIDATES, rr.Clear(recursive=False))
        chosen = getattr(d, "chosen", None) if chosen_index is not None else None
        if chosen is not None and chosen.trajectory is not None:
            tr = chosen.trajectory
            self.rec.log(Paths.CHOSEN, rr.LineStrips3D(
                [np.column_stack([tr.poses[:, :2], np.full(len(tr), 0.06)])], colors=[_CHOSEN], radii=0.03,
                labels=[f"chosen {chosen.direction.name.lower()} {math.degrees(chosen.deviation_rad):+.0f} deg "
                        f"Q={chosen.score:.3g} ({getattr(d, 'choice_rule', '')})"]))
        else:
            self.rec.log(Paths.CHOSEN, rr.Clear(recursive=False))
        n_safe = sum(1 for c in getattr(d, "candidates", ()) or () if getattr(c, "safe", False))
        text = (f"filter: {verdict}{q}" + ("" if threshold is None else f" (threshold {threshold:.3g})")
                + ("" if step is None else f", N3D {step.n3d}")
                + (f", {len(getattr(d, 'candidates', ()))} candidates ({n_safe} safe)" if strips else "")
                + (f": {d.reason}" if getattr(d, "reason", "") else ""))
        level = "INFO" if verdict in ("safe", "unscored") else "WARN"
        self.rec.log(Paths.LOG_FILTER, rr.TextLog(text, level=level))

    def _replan_failed(self, ev: Event) -> None:
        rr = _rr()
        self._planner_time(ev)
        self.rec.log(Paths.LOG_FILTER, rr.TextLog(f"filter: replan from the recovery failed: {ev.payload['error']}",
                                                  level="ERROR"))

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
        self.rec.log(Paths.LOG_LEARNING, rr.TextLog(f"episode {self._episode}: {p.get('steps')} steps, ended by {end} "
                                                 f"({p.get('reason')})", level="INFO"))
        self._episode += 1
        self._steps_xy = []

    def _text(self, ev: Event) -> None:
        rr = _rr()
        self._time(ev)
        level = {"warn": "WARN", "error": "ERROR"}.get(ev.payload.get("level", "info"), "INFO")
        self.rec.log(Paths.LOG_RUN, rr.TextLog(str(ev.payload["text"]), level=level))
