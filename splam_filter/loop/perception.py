"""What a closed loop is fed with: a perception source (deployment) and, separately, a judge (evaluation).

The source sees sensor frames only (:class:`~splam_filter.core.protocols.SensorFrame`: image, time, wheel
odometry); the judge sees the same frame with its ground truth and says whether perception has failed.
A deployment composes a source alone (``judge=None``: nothing stops the loop for perception);
the navigator's evaluation runs and the training environment compose both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from splam_filter.core.events import EventHub
from splam_filter.core.protocols import PerceptionSource, SlamBackend
from splam_filter.slam.failure import FailureConfig, FailureVerdict
from splam_filter.slam.session import METRIC_WINDOW, METRIC_WINDOW_PATH_M, SlamJudge, SlamSession


@runtime_checkable
class Judge(Protocol):
    """Judges perception on one frame against ground truth (evaluation only).

    :meth:`judge` is called after the source was fed the frame, with the simulator's frame (which carries
    ``world_from_camera``, the true camera pose, and ``world_from_base``).  It returns the frame's
    :class:`~splam_filter.slam.failure.FailureVerdict`.  A judge may also offer ``begin_step()``: the loop
    calls it at the start of every executed drive (one action, one committed prefix, one init manoeuvre), and
    ``end_step() -> FailureVerdict | None`` after its last frame (a verdict held back until then, or None).
    """

    def judge(self, frame: Any) -> FailureVerdict: ...


@dataclass(frozen=True, eq=False)
class Perception:
    """A perception source and the judge that evaluates it (None: deployment, nothing judges)."""

    source: PerceptionSource
    judge: Judge | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.source, PerceptionSource):
            raise TypeError(f"Perception.source must be a PerceptionSource (feed, perception, tracking_state, "
                            f"pose_estimate), got {type(self.source).__name__}")
        if self.judge is not None and not isinstance(self.judge, Judge):
            raise TypeError(f"Perception.judge must be a Judge (judge(frame) -> FailureVerdict) or None, "
                            f"got {type(self.judge).__name__}")


def slam_perception(backend: SlamBackend, world: Any, *, failure: FailureConfig | None = None,
                    hub: EventHub | None = None, backend_name: str = "slam",
                    metric_window: int | None = METRIC_WINDOW,
                    metric_window_path_m: float | None = METRIC_WINDOW_PATH_M, metric_mode: str = "fit") -> Perception:
    """``backend`` in ``world`` (a :class:`~splam_filter.sim.world.World`: its camera mount and model) as a
    :class:`SlamSession` source judged by a :class:`SlamJudge` with ``failure``.  The backend stays the caller's."""
    session = SlamSession(backend, world.camera.base_from_camera(), world.camera_model(), metric_window=metric_window,
                          metric_window_path_m=metric_window_path_m, metric_mode=metric_mode, hub=hub,
                          backend_name=backend_name)
    return Perception(session, SlamJudge(session, failure))


__all__ = ["Judge", "Perception", "slam_perception"]
