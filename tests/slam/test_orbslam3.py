"""ORB-SLAM3 backend: settings, state mapping, child-process failures, tracking on real and rendered frames.

ORB-SLAM3 is not deterministic: no test asserts exact poses, only tracked
fractions and error bounds.
"""

from __future__ import annotations

import importlib.util
import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from splam_filter.core.errors import (
    ConfigError,
    DependencyNotInstalled,
    InvalidInputError,
    SlamCrashedError,
    SlamTimeoutError,
    VocabularyError,
)
from splam_filter.core.events import EventHub
from splam_filter.core.protocols import SlamBackend
from splam_filter.core.types import CameraModel, TrackingState
from splam_filter.slam import orbslam3 as O
from splam_filter.slam.settings import OrbExtractorConfig, settings_yaml

HAVE_ORBSLAM3 = importlib.util.find_spec("pyorbslam3") is not None
needs_orbslam3 = pytest.mark.skipif(not HAVE_ORBSLAM3, reason="pyorbslam3 (the GPL-3 'orbslam3' extra) is not installed")
DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
KITTI = DATA / "kitti_seq1"
CAM = CameraModel.from_fovy(640, 480, 60.0)


# ----------------------------------------------------------------- settings
def test_settings_yaml_has_the_v1_keys(tmp_path):
    import cv2

    cam = CameraModel(1226, 370, 707.0912, 707.0912, 601.8873, 183.1104)
    text = settings_yaml(cam, 10.0, OrbExtractorConfig(n_features=1500))
    assert text.startswith("%YAML:1.0\n")
    p = tmp_path / "s.yaml"
    p.write_text(text)
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    assert fs.getNode("File.version").string() == "1.0"
    assert fs.getNode("Camera.type").string() == "PinHole"
    assert fs.getNode("Camera1.fx").real() == pytest.approx(707.0912)
    assert fs.getNode("Camera1.cx").real() == pytest.approx(601.8873)
    assert fs.getNode("Camera1.cy").real() == pytest.approx(183.1104)
    assert fs.getNode("Camera1.k1").real() == 0.0
    assert int(fs.getNode("Camera.width").real()) == 1226 and int(fs.getNode("Camera.height").real()) == 370
    assert int(fs.getNode("Camera.fps").real()) == 10
    assert int(fs.getNode("ORBextractor.nFeatures").real()) == 1500
    assert int(fs.getNode("ORBextractor.nLevels").real()) == 8
    assert fs.getNode("ORBextractor.scaleFactor").real() == pytest.approx(1.2)
    assert not fs.getNode("Viewer.ViewpointF").empty()


def test_settings_and_config_validation():
    with pytest.raises(ConfigError):
        settings_yaml(CAM, 0.0)
    with pytest.raises(ConfigError):
        OrbExtractorConfig(n_levels=0)
    with pytest.raises(ConfigError):
        O.OrbSlam3Config(fps=-1)
    with pytest.raises(ConfigError):
        O.OrbSlam3Config(recycle_every_n_episodes=0)
    with pytest.raises(ConfigError):
        O.OrbSlam3Config(track_timeout_s=0)


def test_missing_pyorbslam3_names_the_pip_command(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "pyorbslam3" else real(name, *a))
    with pytest.raises(DependencyNotInstalled, match=r"pip install 'splam_filter\[orbslam3\]'"):
        O.OrbSlam3Backend(CAM)


# ------------------------------------------------------------ state mapping
def _run(mapper: O.TrackingStateMapper, states):
    out = []
    for s in states:
        ts = mapper.update(s, s in ("OK", "OK_KLT"))
        out.append((ts, mapper.map_id))
    return out


def test_state_mapping_relocalisation_and_new_maps():
    NI, OK, RL, L = TrackingState.NOT_INITIALIZED, TrackingState.OK, TrackingState.LOST, TrackingState.RELOCALIZED
    got = _run(O.TrackingStateMapper(), ["NO_IMAGES_YET", "NOT_INITIALIZED", "OK", "RECENTLY_LOST", "OK", "OK", "LOST", "NO_IMAGES_YET", "NOT_INITIALIZED", "OK"])
    assert got == [(NI, 0), (NI, 0), (OK, 0), (RL, 0), (L, 0), (OK, 0), (RL, 0), (NI, 1), (NI, 1), (OK, 1)]


def test_state_mapping_without_relocalisation_stays_lost():
    m = O.TrackingStateMapper(relocalize=False)
    got = [s for s, _ in _run(m, ["NOT_INITIALIZED", "OK", "RECENTLY_LOST", "OK", "NOT_INITIALIZED", "OK"])]
    assert got[:2] == [TrackingState.NOT_INITIALIZED, TrackingState.OK]
    assert all(s == TrackingState.LOST for s in got[2:]) and m.lost_for_good


def test_state_mapping_rejects_unknown_states():
    with pytest.raises(Exception, match="unknown tracking state"):
        O.TrackingStateMapper().update("BANANA", False)


# ------------------------------------------------------- the child process
@pytest.fixture
def backend():
    if not HAVE_ORBSLAM3:
        pytest.skip("pyorbslam3 (the GPL-3 'orbslam3' extra) is not installed")
    b = O.OrbSlam3Backend(CAM, O.OrbSlam3Config(track_timeout_s=2.0, startup_timeout_s=60.0))
    yield b
    b.close()


@needs_orbslam3
def test_backend_starts_loads_the_shipped_vocabulary_and_checks_input(backend):
    assert isinstance(backend, SlamBackend)
    out = backend.track(np.zeros((480, 640, 3), np.uint8), 0.0)
    assert out.tracking == TrackingState.NOT_INITIALIZED and out.slam_from_camera is None
    assert out.points_slam.shape == (0, 3)
    assert backend.map_changed is False and out.map_corrected is False
    assert "Vocabulary loaded" in backend.log_path.read_text()  # ORB-SLAM3 accepted the file
    with pytest.raises(InvalidInputError, match="shape"):
        backend.track(np.zeros((100, 100, 3), np.uint8), 1.0)
    with pytest.raises(InvalidInputError, match="increase"):
        backend.track(np.zeros((480, 640, 3), np.uint8), 0.0)


@needs_orbslam3
def test_child_abort_becomes_slam_crashed_and_reset_recovers(backend):
    hub = EventHub()
    seen = []
    hub.subscribe(lambda ev: seen.append(ev))
    backend._hub = hub
    backend.track(np.zeros((480, 640, 3), np.uint8), 0.0)
    pid = backend.child_pid
    with pytest.raises(SlamCrashedError, match="SIGABRT"):
        backend._test_command("_test_abort")
    with pytest.raises(SlamCrashedError, match="reset"):
        backend.track(np.zeros((480, 640, 3), np.uint8), 0.1)
    backend.reset()
    assert backend.child_pid != pid
    assert backend.track(np.zeros((480, 640, 3), np.uint8), 0.0).tracking == TrackingState.NOT_INITIALIZED
    assert any(ev.payload.get("level") == "error" and "died" in ev.payload["text"] for ev in seen)


@needs_orbslam3
def test_child_killed_by_sigkill_becomes_slam_crashed(backend):
    backend.track(np.zeros((480, 640, 3), np.uint8), 0.0)
    os.kill(backend.child_pid, signal.SIGKILL)
    with pytest.raises(SlamCrashedError, match="SIGKILL"):
        backend.track(np.zeros((480, 640, 3), np.uint8), 0.1)
    # the caller carries on: a new backend works
    with O.OrbSlam3Backend(CAM) as b2:
        assert b2.track(np.zeros((480, 640, 3), np.uint8), 0.0).tracking == TrackingState.NOT_INITIALIZED


@needs_orbslam3
def test_hang_becomes_slam_timeout_and_the_child_is_killed(backend):
    backend.track(np.zeros((480, 640, 3), np.uint8), 0.0)
    pid = backend.child_pid
    t0 = time.monotonic()
    with pytest.raises(SlamTimeoutError, match="did not answer"):
        backend._test_command("_test_hang", 60)
    assert time.monotonic() - t0 < 10
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


@needs_orbslam3
def test_bad_vocabulary_is_refused_before_orbslam3_sees_it(tmp_path):
    bad = tmp_path / "voc.txt"
    bad.write_text("hello\n")
    with pytest.raises(VocabularyError, match="build_vocabulary"):
        O.OrbSlam3Backend(CAM, O.OrbSlam3Config(vocabulary_path=str(bad)))


@needs_orbslam3
def test_recycling_keeps_the_child_between_episodes():
    with O.OrbSlam3Backend(CAM, O.OrbSlam3Config(recycle_every_n_episodes=2)) as b:
        b.track(np.zeros((480, 640, 3), np.uint8), 0.0)
        pid = b.child_pid
        b.reset()
        assert b.child_pid == pid  # ORB-SLAM3's own reset
        b.track(np.zeros((480, 640, 3), np.uint8), 0.0)
        b.reset()
        assert b.child_pid != pid and b.n_children_started == 2


# ------------------------------------------------------------------- KITTI
def _kitti():
    from splam_filter.slam.kitti import load_kitti_clip

    if not KITTI.is_dir():
        pytest.skip(f"KITTI clip not found at {KITTI}")
    clip = load_kitti_clip(KITTI)
    return clip.images, clip.gt_world_from_camera[:, :3, :], clip.camera


@needs_orbslam3
@pytest.mark.slow
def test_tracks_the_kitti_clip_paced(capfd):
    from splam_filter.core.alignment import ate_rmse

    frames, gt, cam = _kitti()
    # 10 Hz camera; fed at 5 Hz wall time so a loaded CI machine still leaves local mapping enough CPU
    with O.OrbSlam3Backend(cam, O.OrbSlam3Config(fps=10.0, pace_fps=5.0)) as b:
        outs = [b.track(f, 0.1 * i) for i, f in enumerate(frames)]
    captured = capfd.readouterr()
    assert "ORB" not in captured.out and "Vocabulary" not in captured.out  # C++ output went to the log
    print("KITTI states:", _states(outs))
    ok = [i for i, o in enumerate(outs) if o.tracking in (TrackingState.OK, TrackingState.RELOCALIZED)]
    frac = len(ok) / len(frames)
    est = np.array([outs[i].slam_from_camera[:3, 3] for i in ok])
    ate = ate_rmse(est, gt[ok, :, 3], align="sim3")
    print(f"KITTI: tracked {len(ok)}/{len(frames)} ({frac:.2f}), Sim(3) ATE {ate.rmse_m:.3f} m over {np.linalg.norm(gt[-1, :, 3]):.1f} m")
    assert frac >= 0.8
    assert ate.rmse_m < 1.0  # ~60 m of driving
    # slam_from_camera is camera-to-map: the camera moves along its own +z (forward)
    assert outs[ok[-1]].slam_from_camera[2, 3] > 0
    assert all(o.points_slam.shape[1] == 3 and len(o.points_slam) > 20 for o in (outs[i] for i in ok))
    assert len({o.map_id for o in outs}) == 1


# ------------------------------------------------------------ rendered world
def _world_or_skip():
    try:
        from splam_filter.sim.world import World  # noqa: F401
    except ImportError as e:
        pytest.skip(f"the MuJoCo world is not available ({e})")
    return World


def _room(seed: int, north: str = "rich", floor: str = "sparse", sx: float = 6.0, sy: float = 4.0):
    """A 6 m x 4 m room, walls textured ``rich`` except the north one (test seeds, not a built-in map)."""
    from splam_filter.sim.mapspec import Light, MapSpec, Texture, Wall

    def tex(i: int, kind: str = "rich") -> Texture:
        return Texture(kind, seed=seed * 65536 + i)

    walls = (
        Wall(0, 0, sx, 0, 0.15, 2.5, tex(2)),
        Wall(sx, 0, sx, sy, 0.15, 2.5, tex(3)),
        Wall(sx, sy, 0, sy, 0.15, 2.5, tex(4, north)),
        Wall(0, sy, 0, 0, 0.15, 2.5, tex(5)),
    )
    lights = (Light(sx / 3, sy / 2, 2.4), Light(2 * sx / 3, sy / 2, 2.4))
    return MapSpec(f"orbslam3_test_{seed}", sx, sy, walls, (), lights, (), tex(0, floor), seed=seed)


def _drive(start, segments, dt_s: float):
    """Unicycle poses from ``start`` (x, y, yaw) through (v m/s, omega rad/s, duration s) segments."""
    from splam_filter.core.types import Pose2D

    x, y, th = start
    poses = [Pose2D(x, y, th)]
    for v, w, T in segments:
        for _ in range(int(round(T / dt_s))):
            x, y, th = x + v * math.cos(th) * dt_s, y + v * math.sin(th) * dt_s, th + w * dt_s
            poses.append(Pose2D(x, y, th))
    return poses


def _run_world(spec, poses):
    World = _world_or_skip()
    from splam_filter.sim.world import CameraConfig

    cam = CameraConfig()
    with World.from_spec(spec, camera=cam) as world, O.OrbSlam3Backend(cam.camera_model(), O.OrbSlam3Config(fps=cam.rate_hz)) as b:
        outs, gt = [], []
        for i, p in enumerate(poses):
            outs.append(b.track(world.render(p), i * cam.dt_s))
            gt.append(world.world_from_camera(p))
    return outs, np.array(gt)


def _states(outs) -> str:
    return "".join({"ok": "o", "lost": "L", "not_initialized": "n", "relocalized": "R"}[o.tracking.value] for o in outs)


@needs_orbslam3
@pytest.mark.slow
def test_tracks_a_rendered_drive_in_a_rich_room():
    from splam_filter.core.alignment import ate_rmse

    poses = _drive((1.0, 1.2, 0.25), [(0.3, 0.1, 4.0)], 1 / 30)  # a 1.2 m gentle left arc at 0.3 m/s
    outs, gt = _run_world(_room(9101), poses)
    s = _states(outs)
    print("rich room drive:", s)
    first = s.find("o")
    assert 0 <= first < 60, f"ORB-SLAM3 did not initialise within 2 s: {s}"
    ok = [i for i, o in enumerate(outs) if o.slam_from_camera is not None]
    assert len(ok) >= 0.9 * (len(outs) - first)
    ate = ate_rmse(np.array([outs[i].slam_from_camera[:3, 3] for i in ok]), gt[ok, :3, 3], align="sim3")
    print(f"tracked {len(ok)}/{len(outs)}, Sim(3) ATE {ate.rmse_m:.3f} m")
    assert ate.rmse_m < 0.1


@needs_orbslam3
@pytest.mark.slow
def test_loses_track_turning_in_place_towards_a_plain_wall():
    # drive 0.45 m east along a plain north wall 1.2 m away, then turn 90 deg in place at 0.5 rad/s to face it
    poses = _drive((1.0, 2.8, 0.0), [(0.3, 0.0, 1.5), (0.0, 0.5, math.pi / 2 / 0.5)], 1 / 30)
    outs, _ = _run_world(_room(9102, north="plain", floor="plain"), poses)
    s = _states(outs)
    print("in-place turn to a plain wall:", s)
    assert "o" in s[:46], f"ORB-SLAM3 should initialise during the drive: {s}"
    assert "o" not in s[-15:] and "R" not in s[-15:], f"tracking should be gone facing the plain wall: {s}"
    assert "L" in s or outs[-1].map_id > 0


@needs_orbslam3
@pytest.mark.slow
def test_relocalises_after_a_blackout_and_stays_lost_when_relocalisation_is_off():
    """A 6 s drive (enough keyframes for ORB-SLAM3 to try relocalising), 10 black frames, then earlier views again.

    Relocalisation queries the keyframe database by bag of words: this also
    checks that the shipped vocabulary discriminates places.
    """
    World = _world_or_skip()
    from splam_filter.sim.world import CameraConfig

    cam = CameraConfig()
    poses = _drive((1.0, 1.2, 0.25), [(0.3, 0.15, 6.0)], cam.dt_s)
    with World.from_spec(_room(9101), camera=cam) as world:
        imgs = [world.render(p) for p in poses]
    n_drive = len(imgs)
    black = [np.zeros_like(imgs[0])] * 10
    sequences = {True: imgs + black + imgs[100:130], False: imgs[:70] + black + imgs[40:70]}
    results = {}
    for relocalize, seq in sequences.items():
        with O.OrbSlam3Backend(cam.camera_model(), O.OrbSlam3Config(fps=cam.rate_hz, relocalize=relocalize)) as b:
            results[relocalize] = [b.track(im, i * cam.dt_s) for i, im in enumerate(seq)]
    on, off = _states(results[True]), _states(results[False])
    print("relocalisation on: ", on)
    print("relocalisation off:", off)
    assert on[n_drive - 30 : n_drive].count("o") >= 25 and "o" in off[:70]
    after = on[n_drive:]
    assert "R" in after, f"no relocalisation: {on}"
    i_r = n_drive + after.index("R")
    assert results[True][i_r].map_id == results[True][n_drive - 1].map_id  # same map
    assert results[True][i_r].slam_from_camera is not None
    assert "o" in on[i_r + 1 :]
    # off: ORB-SLAM3 would start a new map after the blackout (too few keyframes to relocalise);
    # the backend reports LOST from the first loss on
    first_loss = off.index("L")
    assert first_loss >= 70 and set(off[first_loss:]) == {"L"}
