"""ORB-SLAM3 (monocular) as a :class:`~splam_filter.core.protocols.SlamBackend`, in a child process.

Needs the GPL-3 extra ``pip install 'splam_filter[orbslam3]'`` (pyorbslam3);
installing it makes the combined work GPL-3.  pyorbslam3 is never imported in
this process: ORB-SLAM3 runs in a child (``python -m
splam_filter.slam._orbslam3_worker``) so that

* a segfault or abort inside ORB-SLAM3 becomes :class:`SlamCrashedError` and a
  hang becomes :class:`SlamTimeoutError` (the child is killed); the caller
  survives and can :meth:`OrbSlam3Backend.reset` to get a fresh child;
* its C++ output goes to a log file, not to the caller's stdout;
* state that survives ORB-SLAM3 instances inside one process (later instances
  behave differently from fresh ones) is discarded: by default every episode
  (every :meth:`~OrbSlam3Backend.reset`) gets a fresh child
  (``recycle_every_n_episodes``).

Pacing.  ORB-SLAM3 must be fed at the camera rate: its local mapping runs in
its own thread and, on 2 cores, falls behind when frames arrive faster than
the rate it was configured for; tracking is then lost after a few dozen
frames (KITTI clip unpaced: lost after 13-21 frames; paced at 10 Hz: 50/51
tracked).  So by default :meth:`~OrbSlam3Backend.track` sleeps until at
least ``1 / fps`` wall seconds (``1 / pace_fps`` if set) have passed since the
previous frame was fed: a closed loop with this backend runs no faster than
real time.  On a loaded machine ORB-SLAM3 also gets less CPU per frame; a
lower ``pace_fps`` compensates.  Turn ``pace`` off only for offline
throughput measurements.

Determinism.  ORB-SLAM3 is multi-threaded (tracking, local mapping, loop
closing) and NOT deterministic: the same frames give slightly different poses,
and occasionally a different tracking outcome, from run to run.

Tracking states (ORB-SLAM3 -> :class:`TrackingState`):

* SYSTEM_NOT_READY, NO_IMAGES_YET, NOT_INITIALIZED -> NOT_INITIALIZED;
* OK, OK_KLT -> OK, or RELOCALIZED for the first OK after LOST in the same map;
* RECENTLY_LOST (it is trying to relocalise), LOST -> LOST.

``map_id`` starts at 0 and increases by one each time ORB-SLAM3 drops back to
initialisation after having tracked (it started a new map in its atlas, or
reset a young one): poses with different ``map_id`` are in unrelated frames.
``slam_from_camera`` is ORB-SLAM3's ``pose_wc`` (camera to its world/map
frame; ``T_cw`` inverted), reported only while OK/RELOCALIZED.
``n_keyframes`` is always 0: pyorbslam3 does not expose it.  ORB-SLAM3 may
close loops or merge the active map into an older one (after which poses
are in the older map's frame) without a new ``map_id``; the backend's
``map_changed`` attribute is True after a frame at which ORB-SLAM3 reported
such a big change, so a consumer can re-estimate its SLAM-to-world alignment.

Relocalisation off (``relocalize=False``): ORB-SLAM3 always tries to
relocalise; this backend then reports LOST for the rest of the episode
after the first loss (frames are no longer fed) until :meth:`reset`.
"""

from __future__ import annotations

import importlib.util
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np

from splam_filter.core.errors import (
    ConfigError,
    DependencyNotInstalled,
    InvalidInputError,
    SlamCrashedError,
    SlamError,
    SlamTimeoutError,
    VocabularyError,
)
from splam_filter.core.events import Kinds, emit
from splam_filter.core.protocols import SlamOutput
from splam_filter.core.types import CameraModel, TrackingState
from splam_filter.slam.settings import OrbExtractorConfig, write_settings
from splam_filter.slam.vocabulary import REBUILD_COMMAND, check_vocabulary_file, shipped_vocabulary_path

_NOT_INIT = {"SYSTEM_NOT_READY", "NO_IMAGES_YET", "NOT_INITIALIZED"}
_OK = {"OK", "OK_KLT"}
_LOST = {"RECENTLY_LOST", "LOST"}


def require_pyorbslam3() -> None:
    """Raise :class:`DependencyNotInstalled` (naming the pip command) if pyorbslam3 is absent."""
    if importlib.util.find_spec("pyorbslam3") is None:
        raise DependencyNotInstalled("pyorbslam3", "orbslam3", "The ORB-SLAM3 backend")


@dataclass(frozen=True)
class OrbSlam3Config:
    """Configuration of :class:`OrbSlam3Backend`.

    ``vocabulary_path``: DBoW2 text vocabulary (None: the shipped one, built
    from the project's procedural textures).  ``fps``: camera rate in Hz,
    written into ORB-SLAM3's settings and used for pacing (default 30, the
    simulated camera's rate).  ``pace``: sleep so frames are not fed faster
    than ``fps`` in wall time (default on; see the module docstring).
    ``relocalize``: when False, report LOST permanently after the first loss.
    ``recycle_every_n_episodes``: a fresh child process every n episodes
    (default 1: every :meth:`OrbSlam3Backend.reset`); in between, ORB-SLAM3's
    own reset is used.  ``startup_timeout_s``: child start and vocabulary
    load; ``track_timeout_s``: one frame; ``shutdown_timeout_s``: a close.
    ``log_path``: where ORB-SLAM3's output goes (None: a temporary file,
    deleted on close unless the child crashed).  ``orb``: ORB extractor
    settings.  ``pace_fps``: the wall-clock feed rate cap when pacing (None:
    ``fps``); a lower value gives local mapping more time on a loaded machine.
    """

    vocabulary_path: str | None = None
    fps: float = 30.0
    pace: bool = True
    relocalize: bool = True
    recycle_every_n_episodes: int = 1
    startup_timeout_s: float = 60.0
    track_timeout_s: float = 10.0
    shutdown_timeout_s: float = 5.0
    log_path: str | None = None
    orb: OrbExtractorConfig = OrbExtractorConfig()
    pace_fps: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fps) and 0.5 <= self.fps <= 500):
            raise ConfigError(f"OrbSlam3Config.fps must be in [0.5, 500] Hz, got {self.fps}")
        if int(self.recycle_every_n_episodes) != self.recycle_every_n_episodes or self.recycle_every_n_episodes < 1:
            raise ConfigError(f"OrbSlam3Config.recycle_every_n_episodes must be an integer >= 1, got {self.recycle_every_n_episodes}")
        for name in ("startup_timeout_s", "track_timeout_s", "shutdown_timeout_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"OrbSlam3Config.{name} must be > 0 seconds, got {v}")
        if self.pace_fps is not None and not (math.isfinite(self.pace_fps) and 0.1 <= self.pace_fps <= 1000):
            raise ConfigError(f"OrbSlam3Config.pace_fps must be None or in [0.1, 1000] Hz, got {self.pace_fps}")
        if not isinstance(self.orb, OrbExtractorConfig):
            raise ConfigError("OrbSlam3Config.orb must be an OrbExtractorConfig")


class TrackingStateMapper:
    """Maps ORB-SLAM3's per-frame state names to :class:`TrackingState` and a map id (see the module docstring).

    ``update(orb_state, has_pose)`` is called once per frame.  ``map_id``
    increases when ORB-SLAM3 drops back to initialisation after having
    tracked.  With ``relocalize=False`` everything after the first loss is
    LOST (``lost_for_good``).  An OK without a pose is reported as LOST.
    """

    def __init__(self, relocalize: bool = True) -> None:
        self.relocalize = relocalize
        self.map_id = 0
        self._initialised_in_map = False
        self._lost_since_ok = False
        self.lost_for_good = False

    def update(self, orb_state: str, has_pose: bool) -> TrackingState:
        if self.lost_for_good:
            return TrackingState.LOST
        if orb_state in _NOT_INIT:
            if self._initialised_in_map:
                self.map_id += 1  # back to initialisation after tracking: a new (or reset) map
                self._initialised_in_map = False
            self._lost_since_ok = False
            return TrackingState.NOT_INITIALIZED
        if orb_state in _OK and has_pose:
            relocalised = self._lost_since_ok and self._initialised_in_map
            self._initialised_in_map = True
            self._lost_since_ok = False
            return TrackingState.RELOCALIZED if relocalised else TrackingState.OK
        if orb_state in _LOST or orb_state in _OK:
            self._lost_since_ok = True
            if not self.relocalize:
                self.lost_for_good = True
            return TrackingState.LOST
        raise SlamError(f"ORB-SLAM3 reported an unknown tracking state {orb_state!r}")


class OrbSlam3Backend:
    """Monocular ORB-SLAM3 in a child process; implements :class:`SlamBackend`.

    ``track(image_rgb, timestamp_s)`` takes an (H, W, 3) uint8 RGB image of
    the camera's size (or (H, W) grey) and strictly increasing timestamps.
    ``reset()`` starts a new episode, ``close()`` ends the child; usable as a
    context manager.  ``hub``: optional EventHub; gets a ``run.text`` event on
    each tracking-state change (level info, warn for LOST) and on a crash or
    timeout (level error).
    """

    def __init__(self, camera: CameraModel, config: OrbSlam3Config = OrbSlam3Config(), hub=None) -> None:
        if not isinstance(camera, CameraModel):
            raise InvalidInputError(f"OrbSlam3Backend needs a CameraModel, got {type(camera).__name__}")
        if not isinstance(config, OrbSlam3Config):
            raise InvalidInputError(f"OrbSlam3Backend needs an OrbSlam3Config, got {type(config).__name__}")
        require_pyorbslam3()
        self.camera = camera
        self.config = config
        self._hub = hub
        vocab = Path(config.vocabulary_path) if config.vocabulary_path else shipped_vocabulary_path()
        self.vocabulary_path = check_vocabulary_file(vocab)
        self._tmpdir = tempfile.TemporaryDirectory(prefix="splam_orbslam3_")
        self._settings_path = write_settings(Path(self._tmpdir.name) / "settings.yaml", camera, config.fps, config.orb)
        self.log_path = Path(config.log_path) if config.log_path else Path(self._tmpdir.name) / "orbslam3.log"
        self._proc: subprocess.Popen | None = None
        self._conn: Connection | None = None
        self._ready = False
        self._dead_reason: str | None = None
        self._closed = False
        self._episodes_in_child = 0
        self.n_children_started = 0
        self._reset_episode_state()
        self._spawn()

    # ------------------------------------------------------------ lifecycle
    def _reset_episode_state(self) -> None:
        self._states = TrackingStateMapper(relocalize=self.config.relocalize)
        #: True when ORB-SLAM3 reported a big map change (loop closure, map merge, global BA) at the last frame
        self.map_changed = False
        self._last_state: TrackingState | None = None
        self._last_t: float | None = None
        self._last_feed_wall: float | None = None

    def _spawn(self) -> None:
        parent_sock, child_sock = socket.socketpair()
        env = dict(os.environ)
        env.setdefault("OMP_NUM_THREADS", "1")
        # the child imports this package: make sure it finds the same copy as the parent
        pkg_root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = pkg_root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        with open(self.log_path, "a") as log:
            log.write(f"=== splam_filter: ORB-SLAM3 child #{self.n_children_started + 1} ===\n")
        try:
            self._proc = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "splam_filter.slam._orbslam3_worker",
                    "--fd",
                    str(child_sock.fileno()),
                    "--vocab",
                    str(self.vocabulary_path),
                    "--settings",
                    str(self._settings_path),
                    "--log",
                    str(self.log_path),
                ],
                pass_fds=(child_sock.fileno(),),
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                env=env,
                close_fds=True,
            )
        finally:
            child_sock.close()
        self._conn = Connection(parent_sock.detach())
        self._ready = False
        self._dead_reason = None
        self._episodes_in_child = 0
        self.n_children_started += 1

    def _wait_ready(self) -> None:
        if self._ready:
            return
        reply = self._recv(self.config.startup_timeout_s, "starting ORB-SLAM3 and loading the vocabulary")
        if reply[0] == "ready":
            self._ready = True
            return
        self._kill()
        self._dead_reason = f"start-up failed: {reply}"
        if reply[0] == "error" and reply[1] == "dependency":
            raise DependencyNotInstalled("pyorbslam3", "orbslam3", "The ORB-SLAM3 backend")
        if reply[0] == "error" and reply[1] == "construct":
            raise VocabularyError(
                f"ORB-SLAM3 could not be constructed with vocabulary {self.vocabulary_path} ({reply[2]}); "
                f"rebuild the vocabulary with `{REBUILD_COMMAND}`"
            )
        raise SlamError(f"ORB-SLAM3 child sent an unexpected start-up reply {reply!r}")

    def _log_tail(self, n: int = 8) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return "(no log)"
        return " | ".join(lines[-n:]) if lines else "(empty log)"

    def _crashed(self, what: str) -> SlamCrashedError:
        code = None
        if self._proc is not None:
            try:
                code = self._proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self._kill()
                code = self._proc.returncode
        if code is not None and code < 0:
            try:
                how = f"killed by signal {signal.Signals(-code).name}"
            except ValueError:
                how = f"killed by signal {-code}"
        else:
            how = f"exit code {code}"
        self._keep_log = True
        msg = (
            f"the ORB-SLAM3 child process died while {what} ({how}); log {self.log_path}: {self._log_tail()}. "
            "Call reset() to start a fresh ORB-SLAM3"
        )
        self._dead_reason = msg
        self._close_conn()
        emit(self._hub, Kinds.TEXT, self._last_t or 0.0, text=f"orbslam3: {msg}", level="error")
        return SlamCrashedError(msg)

    def _recv(self, timeout_s: float, what: str):
        conn = self._conn
        if conn is None:
            raise SlamCrashedError(self._dead_reason or "the ORB-SLAM3 child is not running; call reset()")
        try:
            if not conn.poll(timeout_s):
                if self._proc is not None and self._proc.poll() is not None:
                    raise self._crashed(what)
                self._kill()
                msg = (
                    f"the ORB-SLAM3 child did not answer within {timeout_s:.1f} s while {what} and was killed; "
                    "call reset() to start a fresh one (raise OrbSlam3Config timeouts if the machine is slow)"
                )
                self._dead_reason = msg
                emit(self._hub, Kinds.TEXT, self._last_t or 0.0, text=f"orbslam3: {msg}", level="error")
                raise SlamTimeoutError(msg)
            return conn.recv()
        except (EOFError, OSError):
            raise self._crashed(what) from None

    def _send(self, msg, payload: bytes | None = None, what: str = "") -> None:
        conn = self._conn
        if conn is None:
            raise SlamCrashedError(self._dead_reason or "the ORB-SLAM3 child is not running; call reset()")
        try:
            conn.send(msg)
            if payload is not None:
                conn.send_bytes(payload)
        except (BrokenPipeError, ConnectionError, OSError):
            raise self._crashed(what or f"receiving {msg[0]!r}") from None

    def _close_conn(self) -> None:
        if self._conn is not None:
            try:
                self._conn.close()
            except OSError:
                pass
            self._conn = None

    def _kill(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
            try:
                self._proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass
        self._close_conn()
        self._ready = False

    def _stop_child(self) -> None:
        """Ask the child to exit; kill it if it does not within the shutdown timeout."""
        if self._proc is None:
            return
        if self._proc.poll() is None and self._conn is not None and self._dead_reason is None:
            try:
                self._conn.send(("close",))
                if self._conn.poll(self.config.shutdown_timeout_s):
                    self._conn.recv()
                self._proc.wait(timeout=self.config.shutdown_timeout_s)
            except (EOFError, OSError, subprocess.TimeoutExpired):
                pass
        self._kill()
        self._proc = None

    @property
    def child_pid(self) -> int | None:
        """Process id of the current ORB-SLAM3 child (None when there is none)."""
        return None if self._proc is None else self._proc.pid

    def reset(self) -> None:
        """End the episode: a fresh child (every ``recycle_every_n_episodes``) or ORB-SLAM3's own reset.

        Also the way back after :class:`SlamCrashedError` / :class:`SlamTimeoutError`.
        """
        self._check_open()
        self._reset_episode_state()
        self._episodes_in_child += 1
        alive = self._proc is not None and self._proc.poll() is None and self._dead_reason is None
        if alive and self._episodes_in_child < self.config.recycle_every_n_episodes:
            self._wait_ready()
            self._send(("reset",), what="resetting")
            reply = self._recv(self.config.track_timeout_s, "resetting")
            if reply[0] != "ok":
                raise SlamError(f"ORB-SLAM3 reset failed: {reply!r}")
            return
        self._stop_child()
        self._spawn()

    def close(self) -> None:
        """Stop the child and remove temporary files (the log is kept after a crash)."""
        if self._closed:
            return
        self._closed = True
        self._stop_child()
        if getattr(self, "_keep_log", False) and self.config.log_path is None:
            keep = Path(tempfile.gettempdir()) / f"splam_orbslam3_crash_{os.getpid()}_{id(self)}.log"
            try:
                keep.write_bytes(self.log_path.read_bytes())
                self.log_path = keep
            except OSError:
                pass
        self._tmpdir.cleanup()

    def __enter__(self) -> "OrbSlam3Backend":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            if not self._closed:
                self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"OrbSlam3Backend(fps={self.config.fps}, pace={self.config.pace}, vocabulary={self.vocabulary_path.name})"

    def _check_open(self) -> None:
        if self._closed:
            raise SlamError("this OrbSlam3Backend is closed; create a new one")

    # ------------------------------------------------------------- tracking
    def _check_image(self, image_rgb: np.ndarray) -> np.ndarray:
        img = np.asarray(image_rgb)
        h, w = self.camera.height_px, self.camera.width_px
        if img.dtype != np.uint8 or img.shape not in ((h, w, 3), (h, w)):
            raise InvalidInputError(
                f"track needs a uint8 RGB image of shape ({h}, {w}, 3) (or grey ({h}, {w})) matching the camera, "
                f"got {img.dtype} {img.shape}"
            )
        return np.ascontiguousarray(img)  # grey goes as is: ORB-SLAM3 works on grey anyway

    def track(self, image_rgb: np.ndarray, timestamp_s: float) -> SlamOutput:
        """Feed one frame; returns the tracking state, pose and tracked points (SLAM frame)."""
        self._check_open()
        self.map_changed = False
        if self._dead_reason is not None:
            raise SlamCrashedError(f"{self._dead_reason} (the backend is dead until reset())")
        img = self._check_image(image_rgb)
        t = float(timestamp_s)
        if not math.isfinite(t):
            raise InvalidInputError(f"timestamp_s must be finite, got {timestamp_s}")
        if self._last_t is not None and t <= self._last_t:
            raise InvalidInputError(f"timestamps must increase: got {t} after {self._last_t}; call reset() for a new episode")
        if self._states.lost_for_good:
            self._last_t = t
            return self._output(t, TrackingState.LOST, None, np.zeros((0, 3)))
        self._wait_ready()
        if self.config.pace and self._last_feed_wall is not None:
            wait = self._last_feed_wall + 1.0 / (self.config.pace_fps or self.config.fps) - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        self._last_feed_wall = time.monotonic()
        self._last_t = t
        h, w = img.shape[:2]
        c = img.shape[2] if img.ndim == 3 else 1
        self._send(("track", t, h, w, c), img.tobytes(), what="tracking a frame")
        reply = self._recv(self.config.track_timeout_s, "tracking a frame")
        if reply[0] != "result":
            raise SlamError(f"ORB-SLAM3 child failed to track: {reply!r}")
        _, state, pose_wc, pts, _n, changed = reply
        self.map_changed = bool(changed)
        if changed:
            emit(self._hub, Kinds.TEXT, t, text="orbslam3: big map change (loop closure, merge or global BA)", level="info")
        return self._map_state(t, state, pose_wc, pts)

    def _map_state(self, t: float, state: str, pose_wc, pts) -> SlamOutput:
        ts = self._states.update(state, pose_wc is not None)
        if ts in (TrackingState.OK, TrackingState.RELOCALIZED):
            pose = np.array(pose_wc, dtype=float)
            points = np.asarray(pts, dtype=float).reshape(-1, 3)
        else:
            pose, points = None, np.zeros((0, 3))
        return self._output(t, ts, pose, points)

    def _output(self, t: float, ts: TrackingState, pose, points) -> SlamOutput:
        if ts != self._last_state:
            prev = "none" if self._last_state is None else self._last_state.value
            text = f"orbslam3: tracking {prev} -> {ts.value} (map {self._states.map_id})"
            emit(self._hub, Kinds.TEXT, t, text=text, level="warn" if ts == TrackingState.LOST else "info")
            self._last_state = ts
        return SlamOutput(timestamp_s=t, tracking=ts, slam_from_camera=pose, points_slam=points, n_keyframes=0,
                          map_id=self._states.map_id, map_corrected=bool(self.map_changed))

    # ----------------------------------------------------------- test hooks
    def _test_command(self, *msg) -> None:
        """Test-only: send a raw command to the child (``_test_abort``, ``_test_hang``, ``_test_exit``)."""
        self._wait_ready()
        self._send(tuple(msg), what=f"running {msg[0]}")
        reply = self._recv(self.config.track_timeout_s, f"running {msg[0]}")
        if reply[0] != "ok":
            raise SlamError(f"unexpected reply {reply!r}")
