"""Core types and protocols.  Imports numpy only."""

from splam_filter.core.errors import *  # noqa: F401,F403
from splam_filter.core.events import Event, EventHub
from splam_filter.core.filter import FilterConfig, FilterDecision, SlamSafetyFilter, Verdict, slam_safety_filter
from splam_filter.core.qtable import PaperReward, QTable, UnvisitedRule
from splam_filter.core.scorers import N3DScorer, NaiveScorer, NbvScorer, OnMismatch, QTableScorer, SvmScorer
from splam_filter.core.wrapper import GeneratorWrapper
from splam_filter.core.protocols import SlamBackend, SlamOutput, Step, StepScorer, TrajectoryGenerator
from splam_filter.core.types import (
    CameraModel,
    Commitment,
    Direction,
    Goal,
    OccupancyGrid,
    PerceptionState,
    Plan,
    PlanningRequest,
    PlanStatus,
    Pose2D,
    TrackingState,
    Trajectory,
    camera_mount,
    se2_to_se3,
    wrap_angle,
)

__all__ = [
    "FilterConfig", "FilterDecision", "GeneratorWrapper", "SlamSafetyFilter", "Verdict", "slam_safety_filter",
    "PaperReward", "QTable", "N3DScorer", "NaiveScorer", "NbvScorer", "OnMismatch", "QTableScorer", "SvmScorer",
    "UnvisitedRule", "CameraModel", "Commitment", "Direction", "Event", "EventHub", "Goal", "OccupancyGrid",
    "PerceptionState", "Plan",
    "PlanningRequest", "PlanStatus", "Pose2D", "SlamBackend", "SlamOutput", "Step", "StepScorer",
    "TrackingState", "Trajectory", "TrajectoryGenerator", "camera_mount", "se2_to_se3", "wrap_angle",
]
