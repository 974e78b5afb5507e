"""Every typed error of the project, in one module.

Each error names the problem and, where there is one, the fix.  Planning
errors carry a :class:`~splam_filter.core.types.PlanStatus` so a navigator can
map them to result codes (as Nav2 does) without string matching.
"""

from __future__ import annotations

from typing import Any


class SplamError(Exception):
    """Base class of every error raised on purpose by splam_filter."""


class ConfigError(SplamError, ValueError):
    """A configuration value is out of range or inconsistent."""


class DependencyNotInstalled(SplamError, ImportError):
    """An optional backend is missing; the message names the pip command."""

    def __init__(self, package: str, extra: str, purpose: str) -> None:
        super().__init__(
            f"{purpose} needs the optional package '{package}', which is not installed. "
            f"Install it with: pip install 'splam_filter[{extra}]'"
        )
        self.package = package
        self.extra = extra


class ViewerNotFoundError(DependencyNotInstalled):
    """The rerun viewer executable is not installed (or not on PATH); the message says how to install it."""

    def __init__(self, searched: str) -> None:
        SplamError.__init__(
            self,
            f"the rerun viewer executable 'rerun' was not found (looked in: {searched}). It ships with the SDK: "
            "pip install 'rerun-sdk>=0.41,<0.42' (then run: rerun path/to/run.rrd), or install the viewer alone "
            "with: cargo install rerun-cli --locked --version '^0.41'",
        )
        self.package = "rerun-sdk"
        self.extra = ""


# --------------------------------------------------------------------- data
class InvalidInputError(SplamError, ValueError):
    """An input value is malformed (NaN, wrong shape, wrong type)."""


class InvalidTrajectoryError(InvalidInputError):
    """A trajectory is empty, has mismatched shapes, non-finite values or non-monotone time."""


class QTableError(InvalidInputError):
    """A Q table has the wrong shape, non-finite entries or a malformed file."""


class BaselineArtifactError(InvalidInputError):
    """A shipped (or given) baseline artifact -- an SVM model or an NBV calibration -- is missing, malformed or lacks
    the metadata it must carry (:mod:`splam_filter.core.shipped`); the message names the file and how to rewrite it."""


class MapFileError(SplamError, ValueError):
    """A map file is malformed. Carries the file, the field and the fix."""

    def __init__(self, file: str, field: str, problem: str, fix: str) -> None:
        super().__init__(f"{file}: field '{field}': {problem}. Fix: {fix}")
        self.file = file
        self.field = field
        self.problem = problem
        self.fix = fix


# ----------------------------------------------------------------- planning
class PlanningError(SplamError):
    """A trajectory generator could not produce a valid trajectory.

    ``status`` is a :class:`~splam_filter.core.types.PlanStatus`.
    """

    status: Any = None

    def __init__(self, message: str, *, generator: str = "") -> None:
        super().__init__(f"[{generator}] {message}" if generator else message)
        self.generator = generator


def _status(name: str):
    from splam_filter.core.types import PlanStatus

    return PlanStatus[name]


class StartInvalidError(PlanningError):
    """The start pose is in collision, outside the map or not finite."""

    @property
    def status(self):  # type: ignore[override]
        return _status("START_INVALID")


class GoalInvalidError(PlanningError):
    """The goal is in collision, outside the map or not finite."""

    @property
    def status(self):  # type: ignore[override]
        return _status("GOAL_INVALID")


class NoPathError(PlanningError):
    """No exact solution was found (an approximate one is not success)."""

    @property
    def status(self):  # type: ignore[override]
        return _status("NO_PATH")


class PlannerTimeoutError(PlanningError):
    """The generator exceeded its time budget."""

    @property
    def status(self):  # type: ignore[override]
        return _status("TIMEOUT")


class SolverFailedError(PlanningError):
    """A numerical solver (IPOPT, ruckig) failed to converge or returned an error."""

    @property
    def status(self):  # type: ignore[override]
        return _status("SOLVER_FAILED")


class InnerGeneratorError(PlanningError):
    """A wrapped generator raised an unexpected exception or returned invalid output."""

    @property
    def status(self):  # type: ignore[override]
        return _status("INNER_FAILED")


class CommitmentError(PlanningError):
    """A wrapper could not carry the inner plan's commitment onto its own trajectory.

    Raised when a re-timer or reshaper would move, drop or change the prefix an
    inner layer (a filter's recovery arc) committed the robot to; executing
    anything else would run motion nobody scored.
    """

    @property
    def status(self):  # type: ignore[override]
        return _status("COMMITMENT_BROKEN")


class ScorerError(PlanningError):
    """A scorer returned NaN, the wrong number of scores or raised."""

    @property
    def status(self):  # type: ignore[override]
        return _status("SCORER_FAILED")


class NoSafeActionError(PlanningError):
    """The filter vetoed the next step and no recovery candidate is safe.

    ``decision`` holds the full :class:`FilterDecision` (every candidate and its score).
    """

    def __init__(self, message: str, *, generator: str = "", decision: Any = None) -> None:
        super().__init__(message, generator=generator)
        self.decision = decision

    @property
    def status(self):  # type: ignore[override]
        return _status("NO_SAFE_ACTION")


# --------------------------------------------------------------------- SLAM
class SlamError(SplamError):
    """A SLAM backend failed as a program (not as tracking)."""


class SlamCrashedError(SlamError):
    """The SLAM child process died (segfault, abort); the caller is unharmed."""


class SlamTimeoutError(SlamError):
    """The SLAM child process did not answer in time and was killed."""


class VocabularyError(SlamError):
    """The ORB vocabulary file is missing or malformed."""


class UnknownBackendError(ConfigError):
    """A SLAM backend name that is not registered (:mod:`splam_filter.slam.registry`); lists the registered ones."""

    def __init__(self, name: object, known: tuple[str, ...]) -> None:
        super().__init__(f"unknown SLAM backend {name!r}; registered: {', '.join(known)} "
                         "(add yours with splam_filter.slam.registry.register_backend)")
        self.name = name
        self.known = tuple(known)


# --------------------------------------------------------------- simulation
class SimulationError(SplamError):
    """The simulated world was asked for something impossible."""


class CollisionError(SimulationError):
    """A commanded pose puts the robot in collision."""


# -------------------------------------------------------------- experiments
class UnknownNameError(ConfigError):
    """A name (map, task, planner, scorer, variant, experiment) that is not one of the valid ones; lists them."""

    def __init__(self, what: str, name: object, valid) -> None:
        valid = tuple(valid)
        super().__init__(f"unknown {what} {name!r}; valid: {', '.join(map(str, valid))}")
        self.what = what
        self.name = name
        self.valid = valid


class NotBuiltYetError(SplamError, NotImplementedError):
    """A documented option whose implementation does not exist yet; the message says what to use instead."""


class ScorerUnavailableError(ConfigError):
    """A scorer cannot be built from what was given (a fitted model or a calibrated threshold is missing)."""


class ResultsMismatchError(SplamError):
    """A results folder holds an experiment with another configuration; it is refused rather than mixed."""


class RayClusterError(SplamError):
    """The Ray cluster of ``eval --ray`` cannot run the evaluation (no connection, no CPUs, a node without
    the same splam_filter); the message names the node and the fix."""
