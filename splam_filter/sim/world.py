"""The MuJoCo scene of a map: textured walls, floor, boxes, lights and the robot's camera.

Built in code with ``mujoco.MjSpec`` from a :class:`~splam_filter.sim.mapspec.MapSpec`.

Surfaces and textures
    Every wall and box is a rectangular prism *mesh* with explicit texture
    coordinates and its own texture atlas: the four side faces and the top
    each map to their own region of one procedurally generated image (see
    :mod:`splam_filter.sim.textures`), so the two faces of a wall and its end
    caps show different, non-repeating patterns, each stretched exactly once
    (no tiling, no ``texuniform`` smearing).  Atlas density:
    ``WorldConfig.texture_px_per_m`` (lowered per surface when a side would
    exceed ``max_texture_px``).  The floor is a slab whose top face carries one
    large unique texture (``floor_px_per_m``).
    Walls are the segment (x0, y0)-(x1, y1) extended by half the thickness at
    both ends (square caps), so walls meeting at a corner close it.  An
    ``image`` texture is stretched over the whole atlas too, so each face
    shows a different part of the image.  Texture patterns are defined in
    pixels, so changing the densities changes their metric scale.

The robot
    A mocap body ``robot`` (cylinder of radius :data:`~splam_filter.core.robot.ROBOT_RADIUS_M` = 0.18 m,
    height 0.3 m, geom group
    3, hidden from its own camera) carrying the camera ``robot_camera``.
    The base frame is on the floor at the axle centre, x forward.

Camera
    :class:`CameraConfig`.  Default vertical field of view 45 deg, which at
    4:3 is 57.8 deg horizontal: the colour camera of the Microsoft Kinect
    (v1) the paper uses (57 x 43 deg).  :meth:`CameraConfig.camera_model`
    gives intrinsics derived exactly from MuJoCo's projection:
    ``f = (h/2) / tan(fovy/2)``, principal point at the image centre, which
    in OpenCV pixel-centre coordinates is ``((w-1)/2, (h-1)/2)``.

Rendering thread
    All rendering runs on one worker thread that owns the OpenGL context and
    its own ``MjData`` (an EGL context is current in one thread only).
    :meth:`World.render` waits for the image; :meth:`World.render_async`
    returns a future, so a caller can render the next frame while it
    processes this one (MuJoCo releases the GIL while it renders; the robot's
    drive prefetches its next frame this way).  The image depends only on the
    pose: identical bytes whichever thread asked, in whatever order.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Sequence

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from splam_filter.core.errors import ConfigError, InvalidInputError, SimulationError  # noqa: E402
from splam_filter.core.robot import ROBOT_RADIUS_M  # noqa: E402
from splam_filter.core.types import CameraModel, Pose2D, camera_mount  # noqa: E402
from splam_filter.sim.mapspec import Box, MapSpec, Texture, Wall  # noqa: E402
from splam_filter.sim.textures import make_texture  # noqa: E402

#: geom group of the robot's own geoms (hidden from its camera, skipped by its range sensor)
ROBOT_GEOM_GROUP = 3
ROBOT_BODY = "robot"
ROBOT_CAMERA = "robot_camera"


# ------------------------------------------------------------------ config
@dataclass(frozen=True)
class CameraConfig:
    """The robot's monocular camera.

    ``fovy_deg``: vertical field of view (MuJoCo's convention); default 45
    deg = 57.8 deg horizontal at 4:3, Kinect v1 colour camera.
    ``rate_hz``: frame rate (30 Hz, Kinect).  ``mount_height_m``: optical
    centre above the floor (0.3 m).  ``forward_offset_m``: ahead of the axle
    centre (0.1 m, inside the 0.18 m body).  ``pitch_rad``: > 0 tilts down.
    """

    width_px: int = 640
    height_px: int = 480
    fovy_deg: float = 45.0
    rate_hz: float = 30.0
    mount_height_m: float = 0.3
    forward_offset_m: float = 0.1
    pitch_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.width_px, int) and isinstance(self.height_px, int)):
            raise ConfigError("CameraConfig width_px and height_px must be integers")
        if not (16 <= self.width_px <= 4096 and 16 <= self.height_px <= 4096):
            raise ConfigError(f"camera size {self.width_px}x{self.height_px} must be within 16..4096 px")
        if not (5.0 <= self.fovy_deg <= 150.0):
            raise ConfigError(f"fovy_deg={self.fovy_deg} must be within 5..150 degrees")
        if not (0.1 <= self.rate_hz <= 1000.0):
            raise ConfigError(f"rate_hz={self.rate_hz} must be within 0.1..1000")
        if not (0.01 <= self.mount_height_m <= 3.0):
            raise ConfigError(f"mount_height_m={self.mount_height_m} must be within 0.01..3 m")
        if not (-1.0 <= self.forward_offset_m <= 1.0):
            raise ConfigError(f"forward_offset_m={self.forward_offset_m} must be within -1..1 m")
        if not (-math.pi / 2 < self.pitch_rad < math.pi / 2):
            raise ConfigError(f"pitch_rad={self.pitch_rad} must be within (-pi/2, pi/2)")

    @classmethod
    def default(cls) -> "CameraConfig":
        """640x480 at 30 Hz (the Kinect's colour stream)."""
        return cls()

    @classmethod
    def fast(cls) -> "CameraConfig":
        """320x240 at 30 Hz: for tests and quick experiments."""
        return cls(width_px=320, height_px=240)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    def base_from_camera(self) -> np.ndarray:
        """4x4 camera pose (OpenCV axes) in the robot base frame."""
        return camera_mount(self.forward_offset_m, 0.0, self.mount_height_m, self.pitch_rad)

    def camera_model(self) -> CameraModel:
        """Pinhole intrinsics exactly matching MuJoCo's rendering, plus the mount."""
        f = 0.5 * self.height_px / math.tan(math.radians(self.fovy_deg) / 2.0)
        return CameraModel(
            self.width_px,
            self.height_px,
            f,
            f,
            (self.width_px - 1) / 2.0,
            (self.height_px - 1) / 2.0,
            tuple(map(tuple, self.base_from_camera())),  # type: ignore[arg-type]
        )


@dataclass(frozen=True)
class WorldConfig:
    """How a map is turned into a MuJoCo scene.

    ``texture_px_per_m``: wall/box texture density (160 px/m: at 2 m the
    default camera sees ~290 px/m, so textures are magnified ~1.8x);
    ``floor_px_per_m``: floor texture density; ``max_texture_px``: cap on a
    texture side (density drops for very long walls).  ``headlight_*``: a
    light on the camera so nothing is black; ``ambient`` lifts shadows.
    ``msaa_samples``: multisample anti-aliasing of the offscreen buffer.
    ``shadows``: lights cast shadows (costly on llvmpipe; off by default).
    ``robot_radius_m`` / ``robot_height_m``: the robot body (Turtlebot-like).
    """

    texture_px_per_m: float = 160.0
    floor_px_per_m: float = 100.0
    max_texture_px: int = 4096
    headlight_ambient: float = 0.45
    headlight_diffuse: float = 0.3
    light_ambient: float = 0.05
    msaa_samples: int = 4
    shadows: bool = False
    robot_radius_m: float = ROBOT_RADIUS_M
    robot_height_m: float = 0.3

    def __post_init__(self) -> None:
        if not (8.0 <= self.texture_px_per_m <= 1024.0 and 8.0 <= self.floor_px_per_m <= 1024.0):
            raise ConfigError("texture_px_per_m and floor_px_per_m must be within 8..1024")
        if not (64 <= self.max_texture_px <= 8192):
            raise ConfigError(f"max_texture_px={self.max_texture_px} must be within 64..8192")
        for name in ("headlight_ambient", "headlight_diffuse", "light_ambient"):
            if not (0.0 <= getattr(self, name) <= 1.0):
                raise ConfigError(f"{name} must be within 0..1")
        if self.msaa_samples not in (0, 1, 2, 4, 8):
            raise ConfigError(f"msaa_samples={self.msaa_samples} must be one of 0, 1, 2, 4, 8")
        if not (0.01 <= self.robot_radius_m <= 2.0 and 0.01 <= self.robot_height_m <= 3.0):
            raise ConfigError("robot_radius_m and robot_height_m must be positive and plausible (<= 2 m, 3 m)")


# ---------------------------------------------------------------- geometry
@dataclass(frozen=True)
class Prism:
    """A rectangular obstacle footprint: centre, yaw, size along its own x/y, height."""

    name: str
    cx: float
    cy: float
    yaw_rad: float
    size_a_m: float  # along the prism's own x
    size_b_m: float  # along the prism's own y
    height_m: float
    texture: Texture

    def corners_xy(self) -> np.ndarray:
        """(4, 2) footprint corners, counter-clockwise."""
        a, b = self.size_a_m / 2, self.size_b_m / 2
        local = np.array([[-a, -b], [a, -b], [a, b], [-a, b]])
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return local @ np.array([[c, s], [-s, c]]) + (self.cx, self.cy)


def wall_prism(wall: Wall, name: str) -> Prism:
    """The solid of a wall: its segment extended by half the thickness at both ends."""
    dx, dy = wall.x1 - wall.x0, wall.y1 - wall.y0
    length = math.hypot(dx, dy)
    if length <= 0.0:
        raise InvalidInputError(f"{name}: wall has zero length; give distinct end points")
    return Prism(
        name,
        (wall.x0 + wall.x1) / 2,
        (wall.y0 + wall.y1) / 2,
        math.atan2(dy, dx),
        length + wall.thickness_m,
        wall.thickness_m,
        wall.height_m,
        wall.texture,
    )


def box_prism(box: Box, name: str) -> Prism:
    return Prism(name, box.x, box.y, box.yaw_rad, box.size_x_m, box.size_y_m, box.height_m, box.texture)


def obstacle_prisms(spec: MapSpec) -> list[Prism]:
    """Every wall and box of a map as a :class:`Prism` (names ``wall_i`` / ``box_i``)."""
    out = [wall_prism(w, f"wall_{i}") for i, w in enumerate(spec.walls)]
    out += [box_prism(b, f"box_{i}") for i, b in enumerate(spec.boxes)]
    return out


def _prism_mesh(a: float, b: float, h: float, uv_rects: Sequence[tuple[float, float, float, float]]):
    """Vertices, faces and texture coordinates of an a x b x h prism (z from 0 to h).

    ``uv_rects``: six (u0, v0, u1, v1) rectangles for the faces: sides 0..3
    (counter-clockwise from the -y side), top, bottom.  Side faces map u along
    the perimeter (left to right for an outside viewer) and v top-to-bottom.
    """
    c = [(-a / 2, -b / 2), (a / 2, -b / 2), (a / 2, b / 2), (-a / 2, b / 2)]
    verts = [(x, y, 0.0) for x, y in c] + [(x, y, h) for x, y in c]
    faces: list[int] = []
    face_tc: list[int] = []
    tcs: list[tuple[float, float]] = []

    def quad(vidx, uvs):
        base = len(tcs)
        tcs.extend(uvs)
        faces.extend([vidx[0], vidx[1], vidx[2], vidx[0], vidx[2], vidx[3]])
        face_tc.extend([base, base + 1, base + 2, base, base + 2, base + 3])

    for k in range(4):
        u0, v0, u1, v1 = uv_rects[k]
        k1 = (k + 1) % 4
        quad((k, k1, k1 + 4, k + 4), [(u0, v1), (u1, v1), (u1, v0), (u0, v0)])
    u0, v0, u1, v1 = uv_rects[4]  # top, seen from above: +x right, +y up the image
    quad((4, 5, 6, 7), [(u0, v1), (u1, v1), (u1, v0), (u0, v0)])
    u0, v0, u1, v1 = uv_rects[5]  # bottom
    quad((0, 3, 2, 1), [(u0, v1), (u0, v0), (u1, v0), (u1, v1)])
    return np.asarray(verts, float), faces, np.asarray(tcs, float), face_tc


def _atlas_layout(a: float, b: float, h: float, px_per_m: float, max_px: int):
    """Atlas size (w, h) px and six uv rects: row 0: sides 0+1, row 1: sides 2+3, row 2: top."""
    width_m, height_m = a + b, 2 * h + b
    ppm = min(px_per_m, max_px / max(width_m, height_m))
    w_px = max(8, int(math.ceil(width_m * ppm)))
    h_px = max(8, int(math.ceil(height_m * ppm)))
    ua, ub = a / width_m, 1.0
    r0, r1, r2 = h / height_m, 2 * h / height_m, 1.0
    rects = [
        (0.0, 0.0, ua, r0),
        (ua, 0.0, ub, r0),
        (0.0, r0, ua, r1),
        (ua, r0, ub, r1),
        (0.0, r1, ua, r2),
        (ua, r1, ub, r2),  # bottom (never seen): the spare corner
    ]
    return w_px, h_px, rects


# -------------------------------------------------------------------- world
class World:
    """A compiled MuJoCo scene of a map, with the robot's camera renderer.

    Owns an ``mujoco.Renderer``: call :meth:`close` (or use ``with``).
    Rendering is deterministic: the same pose gives identical bytes.
    """

    def __init__(
        self,
        spec: MapSpec,
        model: "mujoco.MjModel",
        camera: CameraConfig,
        config: WorldConfig,
    ) -> None:
        self.spec = spec
        self.model = model
        self.data = mujoco.MjData(model)
        self.camera = camera
        self.config = config
        self._robot_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROBOT_BODY)
        self._camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, ROBOT_CAMERA)
        self._mocap = int(model.body_mocapid[self._robot_body])
        self._option = mujoco.MjvOption()
        self._option.geomgroup[ROBOT_GEOM_GROUP] = 0
        self._render_data = mujoco.MjData(model)  # used by the render thread only
        self._executor: ThreadPoolExecutor | None = ThreadPoolExecutor(1, thread_name_prefix="splam-render")
        self._renderer: mujoco.Renderer | None = None
        try:
            self._renderer = self._executor.submit(mujoco.Renderer, model, camera.height_px, camera.width_px).result()
        except Exception:
            self._executor.shutdown(wait=True)
            self._executor = None
            raise
        self._pose: Pose2D | None = None

    # -- construction
    @classmethod
    def from_spec(
        cls,
        spec: MapSpec,
        camera: CameraConfig | None = None,
        config: WorldConfig | None = None,
        markers_xyz: Sequence[tuple[float, float, float]] = (),
        marker_radius_m: float = 0.02,
    ) -> "World":
        """Build and compile the scene.

        ``markers_xyz``: small emissive spheres at world points (calibration
        and visual debugging; they are not obstacles for the robot).
        """
        camera = camera or CameraConfig.default()
        config = config or WorldConfig()
        s = build_mjspec(spec, camera, config, markers_xyz, marker_radius_m)
        try:
            model = s.compile()
        except Exception as e:  # mujoco raises ValueError with the compiler message
            raise SimulationError(f"MuJoCo could not compile map {spec.name!r}: {e}") from e
        # near plane 2 cm (MuJoCo's znear/zfar are relative to the model extent)
        model.vis.map.znear = 0.02 / model.stat.extent
        model.vis.map.zfar = 100.0 / model.stat.extent
        return cls(spec, model, camera, config)

    # -- robot pose
    def set_robot_pose(self, pose: Pose2D) -> None:
        """Move the robot (mocap body) to ``pose`` and update kinematics."""
        self._pose_robot(self.data, pose)
        self._pose = pose

    def _pose_robot(self, d: "mujoco.MjData", pose: Pose2D) -> None:
        d.mocap_pos[self._mocap] = (pose.x, pose.y, 0.0)
        d.mocap_quat[self._mocap] = (math.cos(pose.yaw / 2), 0.0, 0.0, math.sin(pose.yaw / 2))
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)

    @property
    def robot_body_id(self) -> int:
        return self._robot_body

    def camera_model(self) -> CameraModel:
        return self.camera.camera_model()

    def world_from_camera(self, pose: Pose2D) -> np.ndarray:
        """4x4 camera pose (OpenCV axes) in the world for a robot at ``pose``."""
        return pose.world_from_base() @ self.camera.base_from_camera()

    def world_from_camera_mujoco(self) -> np.ndarray:
        """The current camera pose as MuJoCo computed it, converted to OpenCV axes (for checks)."""
        T = np.eye(4)
        R = self.data.cam_xmat[self._camera_id].reshape(3, 3)
        T[:3, :3] = R @ np.diag([1.0, -1.0, -1.0])  # MuJoCo camera: x right, y up, looks along -z
        T[:3, 3] = self.data.cam_xpos[self._camera_id]
        return T

    # -- rendering
    def _render_job(self, pose: Pose2D, depth: bool) -> np.ndarray:
        """Runs on the render thread: pose the robot in the render data and draw."""
        d = self._render_data
        self._pose_robot(d, pose)
        r = self._renderer
        if depth:
            r.enable_depth_rendering()
        try:
            r.update_scene(d, camera=self._camera_id, scene_option=self._option)
            out = r.render()
        finally:
            if depth:
                r.disable_depth_rendering()
        if depth:
            return np.ascontiguousarray(out, dtype=np.float32)
        return np.ascontiguousarray(out)

    def _submit(self, pose: Pose2D, depth: bool) -> "Future[np.ndarray]":
        if self._executor is None or self._renderer is None:
            raise SimulationError("this World was closed; build a new one with World.from_spec")
        if not isinstance(pose, Pose2D):
            raise InvalidInputError(f"render needs a Pose2D, got {type(pose).__name__}")
        return self._executor.submit(self._render_job, pose, depth)

    def render_async(self, pose: Pose2D) -> "Future[np.ndarray]":
        """Start rendering the robot camera at ``pose``; the future gives the (H, W, 3) uint8 RGB image.

        Does not move the robot in :attr:`data` (unlike :meth:`render`).
        """
        return self._submit(pose, depth=False)

    def render(self, pose: Pose2D) -> np.ndarray:
        """(H, W, 3) uint8 RGB image from the robot camera at ``pose`` (also poses the robot in :attr:`data`)."""
        fut = self._submit(pose, depth=False)
        self.set_robot_pose(pose)
        return fut.result()

    def render_depth(self, pose: Pose2D) -> np.ndarray:
        """(H, W) float32 depth along the optical axis (metres) from the robot camera."""
        fut = self._submit(pose, depth=True)
        self.set_robot_pose(pose)
        return fut.result()

    # -- lifetime
    def close(self) -> None:
        ex, r = self._executor, self._renderer
        self._executor, self._renderer = None, None
        if ex is not None:
            try:
                if r is not None:
                    ex.submit(r.close).result()  # the GL context is freed in the thread that owns it
            finally:
                ex.shutdown(wait=True)

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # best effort; explicit close() is preferred
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return (
            f"World(map={self.spec.name!r}, {self.camera.width_px}x{self.camera.height_px}"
            f"@{self.camera.rate_hz:g}Hz, ngeom={self.model.ngeom})"
        )


# ------------------------------------------------------------- the MjSpec
def _add_textured_prism(
    s: "mujoco.MjSpec",
    name: str,
    prism_size: tuple[float, float, float],
    pos: tuple[float, float, float],
    yaw_rad: float,
    image: np.ndarray,
    uv_rects,
) -> None:
    a, b, h = prism_size
    verts, faces, tcs, face_tc = _prism_mesh(a, b, h, uv_rects)
    mesh = s.add_mesh(name=f"{name}_mesh")
    mesh.uservert = verts.ravel().tolist()
    mesh.userface = faces
    mesh.usertexcoord = tcs.ravel().tolist()
    mesh.userfacetexcoord = face_tc
    tex = s.add_texture(
        name=f"{name}_tex",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        width=int(image.shape[1]),
        height=int(image.shape[0]),
        nchannel=3,
    )
    tex.data = np.ascontiguousarray(image, dtype=np.uint8).tobytes()
    mat = s.add_material(name=f"{name}_mat")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"{name}_tex"
    mat.specular = 0.0
    mat.shininess = 0.0
    mat.reflectance = 0.0
    s.worldbody.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=f"{name}_mesh",
        material=f"{name}_mat",
        pos=list(pos),
        quat=[math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)],
        group=0,
        contype=0,
        conaffinity=0,
    )


def _surface_image(tex: Texture, w_px: int, h_px: int) -> np.ndarray:
    if tex.kind == "image" or tex.image_path is not None:
        return make_texture("image", tex.seed, w_px, h_px, image_path=tex.image_path)
    return make_texture(tex.kind, tex.seed, w_px, h_px)


def build_mjspec(
    spec: MapSpec,
    camera: CameraConfig,
    config: WorldConfig,
    markers_xyz: Sequence[tuple[float, float, float]] = (),
    marker_radius_m: float = 0.02,
) -> "mujoco.MjSpec":
    """The uncompiled ``MjSpec`` of a map (see the module docstring)."""
    s = mujoco.MjSpec()
    s.modelname = spec.name or "map"
    g = s.visual.global_
    g.offwidth = max(int(g.offwidth), camera.width_px)
    g.offheight = max(int(g.offheight), camera.height_px)
    s.visual.quality.offsamples = config.msaa_samples
    s.visual.headlight.ambient = [config.headlight_ambient] * 3
    s.visual.headlight.diffuse = [config.headlight_diffuse] * 3
    s.visual.headlight.specular = [0.0] * 3
    s.visual.headlight.active = 1

    # floor: a 5 cm slab whose top carries one large unique texture
    fw = min(config.max_texture_px, max(8, int(math.ceil(spec.size_x_m * config.floor_px_per_m))))
    fh = min(config.max_texture_px, max(8, int(math.ceil(spec.size_y_m * config.floor_px_per_m))))
    tiny = (0.0, 0.0, 1.0 / fw, 1.0 / fh)  # slab sides: one texel, never seen from inside
    floor_img = _surface_image(spec.floor, fw, fh)
    _add_textured_prism(
        s,
        "floor",
        (spec.size_x_m, spec.size_y_m, 0.05),
        (spec.size_x_m / 2, spec.size_y_m / 2, -0.05),
        0.0,
        floor_img,
        [tiny, tiny, tiny, tiny, (0.0, 0.0, 1.0, 1.0), tiny],
    )
    if spec.ceiling is not None:
        top_z = max([w.height_m for w in spec.walls] + [2.5])
        cimg = _surface_image(spec.ceiling, fw, fh)
        _add_textured_prism(
            s,
            "ceiling",
            (spec.size_x_m, spec.size_y_m, 0.05),
            (spec.size_x_m / 2, spec.size_y_m / 2, top_z),
            0.0,
            cimg,
            [tiny, tiny, tiny, tiny, tiny, (0.0, 0.0, 1.0, 1.0)],
        )

    for p in obstacle_prisms(spec):
        w_px, h_px, rects = _atlas_layout(
            p.size_a_m, p.size_b_m, p.height_m, config.texture_px_per_m, config.max_texture_px
        )
        img = _surface_image(p.texture, w_px, h_px)
        _add_textured_prism(s, p.name, (p.size_a_m, p.size_b_m, p.height_m), (p.cx, p.cy, 0.0), p.yaw_rad, img, rects)

    # lights from the map, plus a faint ambient-only fill
    for i, lt in enumerate(spec.lights):
        light = s.worldbody.add_light(name=f"light_{i}", pos=[lt.x, lt.y, lt.z], dir=[0.0, 0.0, -1.0])
        light.type = mujoco.mjtLightType.mjLIGHT_POINT
        light.diffuse = [float(lt.intensity)] * 3
        light.ambient = [config.light_ambient] * 3
        light.specular = [0.0] * 3
        light.castshadow = bool(config.shadows)

    for i, xyz in enumerate(markers_xyz):
        m = s.add_material(name=f"marker_{i}_mat")
        m.rgba = [1.0, 0.0, 1.0, 1.0]
        m.emission = 1.0
        m.specular = 0.0
        s.worldbody.add_geom(
            name=f"marker_{i}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[marker_radius_m, 0, 0],
            pos=[float(v) for v in xyz],
            material=f"marker_{i}_mat",
            group=2,
            contype=0,
            conaffinity=0,
        )

    # the robot: a mocap body with its body and camera
    body = s.worldbody.add_body(name=ROBOT_BODY, mocap=True, pos=[0.0, 0.0, 0.0])
    body.add_geom(
        name="robot_body",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[config.robot_radius_m, config.robot_height_m / 2, 0],
        pos=[0.0, 0.0, config.robot_height_m / 2],
        rgba=[0.3, 0.3, 0.35, 1.0],
        group=ROBOT_GEOM_GROUP,
        contype=0,
        conaffinity=0,
    )
    p = camera.pitch_rad
    body.add_camera(
        name=ROBOT_CAMERA,
        pos=[camera.forward_offset_m, 0.0, camera.mount_height_m],
        # MuJoCo camera axes: x right, y up (it looks along -z)
        xyaxes=[0.0, -1.0, 0.0, math.sin(p), 0.0, math.cos(p)],
        fovy=camera.fovy_deg,
    )
    return s
