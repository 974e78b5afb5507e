"""The Ray execution backend of the eval runner (``splam-filter eval ... --ray ADDRESS``; extra ``[ray]``).

Same semantics as the process pool (:mod:`splam_filter.experiments.runner`): every :class:`RunSpec` is one
Ray task of 1 CPU calling the same run function (:func:`~splam_filter.experiments.run.run_one`), and this
process stores each record the moment its task finishes (same store, resume, progress and error records):

* a run that raises becomes an ``error`` record with ``ExceptionType: message`` (caught in the task, as in
  a pool worker);
* a task whose worker process dies (a native crash, ``os._exit``, Ray's out-of-memory killer, a lost node)
  is retried once (``RayConfig.max_retries``; the pool likewise re-runs a dead worker's run once, alone) and
  then recorded as ``error`` ("worker process died ..."), and the evaluation carries on;
* Ctrl-C cancels the tasks not finished (``ray.cancel(force=True)``) and re-raises; the finished runs are
  already on disk, so the same command resumes.

``RayConfig.address``: ``local`` starts a private Ray instance on this machine for the evaluation and stops
it afterwards (a try-out; ``num_cpus`` sets its size); ``auto`` joins the cluster this machine belongs to
(``ray start --head`` / ``ray start --address=HEAD:6379`` on the nodes); ``host:port`` joins the cluster
whose head's GCS is there (checked with a TCP connect first: for an address where nothing answers, Ray
itself retries for about 13 minutes); ``ray://host:port`` connects through the Ray client (port 10001 by
default).  If this process already called ``ray.init``, that connection is used as it is.

What a cluster user must do: **install the same splam_filter on every node** (``pip install
'splam_filter[ray]'`` from the same commit or wheel, with its hard dependencies -- MuJoCo renders on each
node, with ``MUJOCO_GL=egl``) and the same Python minor version as the driver.  Ray does not ship the
package: tasks reference :func:`run_one` by module name, so each worker imports its node's splam_filter.
Before any run, one probe task per alive node compares the package's files (sha256 of every file under
``splam_filter/``, code and data) with this process's: a node that cannot import splam_filter or holds other
files stops the evaluation with :class:`~splam_filter.core.errors.RayClusterError` naming the node and
the fix, before a single run is recorded.  The results (``runs.jsonl``, ``config.json``) are written here,
by the driver; the ``.rrd`` files are written by the workers at the path in the spec, so with ``--out`` on
a local disk they land on whichever node ran the run (use a shared filesystem for ``--out``, or
``--no-rrd``).
"""

from __future__ import annotations

import hashlib
import os
import re
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from splam_filter.core.errors import ConfigError, DependencyNotInstalled, RayClusterError
from splam_filter.experiments.run import error_record
from splam_filter.experiments.spec import RunSpec

RunFn = Callable[[RunSpec], Any]

#: environment of every Ray worker started for an evaluation (set before the worker imports anything):
#: EGL rendering and one thread per numerical library, as in a pool worker
WORKER_ENV = {"MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}

_HOST_PORT = re.compile(r"^[A-Za-z0-9_.\-\[\]:]+:[0-9]{1,5}$")


def import_ray():
    """``ray``, or :class:`~splam_filter.core.errors.DependencyNotInstalled` naming ``pip install
    'splam_filter[ray]'``."""
    try:
        import ray
    except ImportError:
        raise DependencyNotInstalled("ray", "ray", "running an evaluation on Ray (--ray ADDRESS)") from None
    return ray


@dataclass(frozen=True)
class RayConfig:
    """Where and how the runs go to Ray (module docstring).

    ``address``: ``local``, ``auto``, ``host:port`` or ``ray://host:port``.  ``num_cpus``: the size of a
    ``local`` instance (None: every core of this machine); a cluster's nodes declare their own CPUs, so it
    is refused with any other address.  ``max_retries``: how often Ray re-runs a task whose worker process
    died before it is recorded as ``error`` (1, as the pool re-runs a dead worker's run once).
    ``check_code``: probe every node for the same splam_filter files before the first run.
    """

    address: str
    num_cpus: int | None = None
    max_retries: int = 1
    check_code: bool = True

    def __post_init__(self) -> None:
        a = self.address
        if not isinstance(a, str) or not (a in ("local", "auto") or _HOST_PORT.match(a)
                                           or (a.startswith("ray://") and _HOST_PORT.match(a[len("ray://"):]))):
            raise ConfigError(f"--ray {a!r} is not a Ray address: use 'local' (start a Ray instance on this machine "
                              "for this evaluation), 'auto' (the cluster this machine joined with `ray start`), "
                              "'HOST:PORT' (a cluster's head, e.g. 10.0.0.5:6379) or 'ray://HOST:PORT' (the Ray "
                              "client, e.g. ray://10.0.0.5:10001)")
        if self.num_cpus is not None:
            if isinstance(self.num_cpus, bool) or not isinstance(self.num_cpus, int) or self.num_cpus < 1:
                raise ConfigError(f"RayConfig.num_cpus must be None or an integer >= 1, got {self.num_cpus!r}")
            if a != "local":
                raise ConfigError(f"RayConfig.num_cpus sizes a 'local' Ray instance; the cluster at {a!r} has the "
                                  "CPUs its nodes declared (ray start --num-cpus N)")
        if isinstance(self.max_retries, bool) or not isinstance(self.max_retries, int) or self.max_retries < 0:
            raise ConfigError(f"RayConfig.max_retries must be an integer >= 0, got {self.max_retries!r}")


def package_digest() -> str:
    """sha256 over every file of the installed splam_filter package (relative path + bytes; caches skipped):
    what the driver and each node must agree on."""
    import splam_filter

    root = Path(splam_filter.__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".pyo"):
            h.update(p.relative_to(root).as_posix().encode() + b"\0")
            h.update(p.read_bytes())
    return h.hexdigest()


def _probe() -> dict[str, Any]:  # pragma: no cover - runs in a Ray worker
    import platform

    import splam_filter

    return {"version": splam_filter.__version__, "digest": package_digest(), "path": splam_filter.__file__,
            "python": platform.python_version(), "host": platform.node()}


def _task(run_fn: RunFn, spec: RunSpec) -> dict[str, Any]:  # pragma: no cover - runs in a Ray worker
    """One run in a Ray worker: the pool worker's setup (``runner._worker_init``), then ``runner._call``."""
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)
    try:  # Ctrl-C is the driver's to handle (it cancels the tasks): a run is never recorded as interrupted
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread of the worker
        pass
    try:
        import cv2

        cv2.setNumThreads(1)
    except ImportError:
        pass
    from splam_filter.experiments.runner import _call

    return _call(run_fn, spec)


#: Ray errors that mean the process running the task is gone (the pool's BrokenProcessPool)
_DEATHS = ("WorkerCrashedError", "NodeDiedError", "OutOfMemoryError", "LocalRayletDiedError")


def _ray_error_message(e: BaseException, retries: int) -> str:
    first = str(e).strip().splitlines()[0] if str(e).strip() else ""
    if type(e).__name__ in _DEATHS:
        return (f"worker process died while running this run (a crash in native code, e.g. the SLAM child, "
                f"os._exit, Ray's out-of-memory killer or a lost node; tried {retries + 1} time(s)): "
                f"Ray {type(e).__name__}: {first}")
    return f"Ray could not run this run: {type(e).__name__}: {first}"


class RayBackend:
    """The :class:`~splam_filter.experiments.runner.Backend` that sends each run to Ray as one task of 1 CPU
    (module docstring).  ``config``: a :class:`RayConfig`."""

    def __init__(self, config: RayConfig) -> None:
        if not isinstance(config, RayConfig):
            raise TypeError(f"RayBackend needs a RayConfig, got {type(config).__name__}")
        self.config = config

    def __repr__(self) -> str:
        return f"RayBackend({self.config!r})"

    def describe(self) -> str:
        c = self.config
        where = (f"a local Ray instance ({c.num_cpus or os.cpu_count()} CPUs)" if c.address == "local"
                 else f"the Ray cluster at {c.address}")
        return f"{where}, one task of 1 CPU per run"

    # ------------------------------------------------------------ connection
    def _connect(self, ray) -> bool:
        """Connect (or start ``local``); True when this backend made the connection and must close it."""
        if ray.is_initialized():
            return False
        c = self.config
        kw: dict[str, Any] = {"runtime_env": {"env_vars": dict(WORKER_ENV)}, "configure_logging": True,
                              "logging_level": "WARNING"}
        if c.address == "local":
            kw.update(num_cpus=c.num_cpus, include_dashboard=False)
        elif not c.address.startswith("ray://") and c.address != "auto":
            self._reachable(c.address)  # Ray itself retries an unreachable GCS for about 13 minutes
        try:
            ray.init(address=c.address, **kw)
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise RayClusterError(
                f"--ray {c.address}: could not connect to Ray ({type(e).__name__}: {e}). Start a cluster with "
                "`ray start --head` on this machine (then --ray auto), give its head's address (HOST:6379, or "
                "ray://HOST:10001 for the Ray client), or use --ray local for a private instance") from None
        return True

    def _reachable(self, address: str, timeout_s: float = 10.0) -> None:
        import socket

        host, _, port = address.rpartition(":")
        try:
            socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
        except OSError as e:
            raise RayClusterError(
                f"--ray {address}: nothing answers at {address} ({type(e).__name__}: {e}); give the address of a "
                "running cluster's head (the GCS port, 6379 by default: `ray start --head` prints it), "
                "ray://HOST:10001 for the Ray client, or use --ray local for a private instance") from None

    def _check_nodes(self, ray) -> int:
        """Probe every alive node with CPUs; returns the cluster's CPU count (or raises RayClusterError)."""
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        nodes = [n for n in ray.nodes() if n.get("Alive") and n.get("Resources", {}).get("CPU", 0) >= 1]
        if not nodes:
            raise RayClusterError(f"--ray {self.config.address}: the cluster has no alive node with a CPU; start "
                                  "workers with `ray start --address=HEAD:6379 --num-cpus N`")
        cpus = int(sum(n["Resources"]["CPU"] for n in nodes))
        if not self.config.check_code:
            return cpus
        mine = package_digest()
        probe = ray.remote(num_cpus=1, max_retries=0)(_probe)
        refs = {probe.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)).remote():
                n for n in nodes}
        fix = ("install the same splam_filter on every node (pip install 'splam_filter[ray]' from the same commit "
               "or wheel as this machine, same Python minor version), then run again")
        for ref, node in refs.items():
            where = f"node {node.get('NodeManagerAddress', '?')} ({node['NodeID'][:12]})"
            try:
                got = ray.get(ref)
            except ray.exceptions.RayError as e:
                first = str(e).strip().splitlines()
                raise RayClusterError(f"--ray {self.config.address}: {where} cannot import splam_filter "
                                      f"({type(e).__name__}: {' '.join(first[-2:])}); {fix}") from None
            if got["digest"] != mine:
                raise RayClusterError(f"--ray {self.config.address}: {where} has other splam_filter files than this "
                                      f"machine (version {got['version']} at {got['path']}, package sha256 "
                                      f"{got['digest'][:12]} vs {mine[:12]} here); {fix}")
        return cpus

    # ------------------------------------------------------------ runs
    def run(self, todo: Sequence[RunSpec], run_fn: RunFn, keep: Callable[[dict[str, Any]], None]) -> None:
        ray = import_ray()
        started = self._connect(ray)
        pending: dict[Any, RunSpec] = {}
        try:
            self._check_nodes(ray)
            task = ray.remote(num_cpus=1, max_retries=self.config.max_retries, retry_exceptions=False)(_task)
            for s in todo:  # all submitted at once: Ray queues what the cluster's CPUs cannot start yet
                pending[task.remote(run_fn, s)] = s
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    s = pending.pop(ref)
                    try:
                        rec = ray.get(ref)
                    except ray.exceptions.RayTaskError as e:  # raised past _call (a BaseException in the run)
                        cause = e.cause if getattr(e, "cause", None) is not None else e
                        rec = error_record(s, f"{type(cause).__name__}: {cause}").to_dict()
                    except ray.exceptions.RayError as e:  # the worker died (after the retries), node lost, OOM, ...
                        rec = error_record(s, _ray_error_message(e, self.config.max_retries)).to_dict()
                    keep(rec)
        except BaseException:
            for ref in pending:
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001 - best effort: the instance may already be gone
                    pass
            raise
        finally:
            if started:
                ray.shutdown()


__all__ = ["RayBackend", "RayConfig", "WORKER_ENV", "import_ray", "package_digest"]
