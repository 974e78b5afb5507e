"""The child process that hosts ORB-SLAM3 (run as ``python -m splam_filter.slam._orbslam3_worker``).

Private to :mod:`splam_filter.slam.orbslam3`.  It talks to the parent over a
socket (``--fd``, a :class:`multiprocessing.connection.Connection`): pickled
command tuples in, pickled reply tuples out; images travel as raw bytes right
after their ``track`` command.  Its stdout and stderr (and so everything
ORB-SLAM3 prints from C++) are redirected at the file-descriptor level to
``--log`` before pyorbslam3 is imported.

Commands -> replies::

    ("track", t_s, h, w, c) + image bytes -> ("result", state, pose_wc | None, points (N, 3) float32, n_tracked, map_changed)
    ("reset",)                             -> ("ok",)
    ("close",)                             -> ("ok",), then exit without ORB-SLAM3's shutdown
    ("_test_abort",) / ("_test_hang", s) / ("_test_exit", code)   test hooks
    anything failing                       -> ("error", kind, message)

At start-up it replies ``("ready", pid)`` or ``("error", kind, message)``.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
import time
import traceback
from multiprocessing.connection import Connection


def _redirect_output(log_path: str) -> None:
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    sys.stdout.flush()
    sys.stderr.flush()
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)


def _flush_c_stdio() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


def _serve(conn: Connection, vocab: str, settings: str) -> int:
    import numpy as np

    try:
        import pyorbslam3
    except ImportError as e:
        conn.send(("error", "dependency", str(e)))
        return 3
    try:
        slam = pyorbslam3.Slam(vocab, settings, pyorbslam3.Sensor.MONOCULAR)
    except Exception as e:  # construction errors come back typed; the parent names the fix
        conn.send(("error", "construct", f"{type(e).__name__}: {e}"))
        return 4
    conn.send(("ready", os.getpid()))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return 0  # parent gone
        cmd = msg[0]
        try:
            if cmd == "track":
                _, t_s, h, w, c = msg
                buf = conn.recv_bytes()
                img = np.frombuffer(buf, dtype=np.uint8).reshape((h, w, c) if c > 1 else (h, w))
                res = slam.track_monocular(img, float(t_s))
                pose = None if res.pose_wc is None else np.asarray(res.pose_wc, dtype=np.float64)
                pts = np.asarray(slam.tracked_map_points(), dtype=np.float32).reshape(-1, 3)
                changed = bool(slam.map_changed())
                conn.send(("result", res.state.name, pose, pts, int(res.num_tracked_points), changed))
            elif cmd == "reset":
                slam.reset()
                conn.send(("ok",))
            elif cmd == "close":
                conn.send(("ok",))
                _flush_c_stdio()
                return 0
            elif cmd == "_test_abort":
                os.abort()
            elif cmd == "_test_hang":
                time.sleep(float(msg[1]))
                conn.send(("ok",))
            elif cmd == "_test_exit":
                _flush_c_stdio()
                os._exit(int(msg[1]))
            else:
                conn.send(("error", "protocol", f"unknown command {cmd!r}"))
        except Exception as e:
            conn.send(("error", "python", f"{type(e).__name__}: {e}\n{traceback.format_exc()}"))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--fd", type=int, required=True)
    ap.add_argument("--vocab", required=True)
    ap.add_argument("--settings", required=True)
    ap.add_argument("--log", required=True)
    a = ap.parse_args(argv)
    _redirect_output(a.log)
    conn = Connection(a.fd)
    code = _serve(conn, a.vocab, a.settings)
    _flush_c_stdio()
    # skip interpreter and ORB-SLAM3 teardown (its threads and shutdown can hang or segfault)
    os._exit(code)


if __name__ == "__main__":
    main()
