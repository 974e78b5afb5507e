"""The closed-loop step, shared by the navigator and the training environment.

One place for what both do with the simulated robot: initialise monocular SLAM with a
short manoeuvre (retried, with a fresh backend per attempt where asked), execute a
trajectory prefix frame by frame relative to where the robot truly is, feed every
frame's sensor data to a :class:`~splam_filter.core.protocols.PerceptionSource`,
judge it against ground truth with a separate :class:`Judge`, stop on failure, and
return a typed :class:`StepOutcome`.

* :mod:`splam_filter.loop.step`: :func:`execute`, :func:`initialise`, :func:`relative_motion`,
  :class:`StepStatus` / :class:`StepOutcome`, :class:`InitRule` / :class:`InitStatus` / :class:`InitOutcome`,
  :class:`TextureSearch` (look around and face texture before initialising) / :func:`look_around`,
  :func:`turn_to` (turn in place to a believed heading, unseen by SLAM).
* :mod:`splam_filter.loop.perception`: :class:`Perception` (a source and its judge),
  :func:`slam_perception` (a SLAM backend as both), the :class:`Judge` protocol.

Imports :mod:`splam_filter.sim.robot` and :mod:`splam_filter.slam`; the navigator
(:mod:`splam_filter.sim.navigator`) and :mod:`splam_filter.learning.env` import it.
"""

from splam_filter.loop.perception import Judge, Perception, slam_perception
from splam_filter.loop.step import (
    InitOutcome,
    InitRule,
    InitStatus,
    LookAround,
    StepOutcome,
    StepStatus,
    TextureSearch,
    execute,
    initialise,
    look_around,
    manoeuvre_free,
    relative_motion,
    texture_score,
    turn_to,
)

__all__ = ["InitOutcome", "InitRule", "InitStatus", "Judge", "LookAround", "Perception", "StepOutcome", "StepStatus",
           "TextureSearch", "execute", "initialise", "look_around", "manoeuvre_free", "relative_motion",
           "slam_perception", "texture_score", "turn_to"]
