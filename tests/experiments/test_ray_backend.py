"""The Ray execution backend: its config, the error without ray, and real runs through a local Ray instance.

The local-instance tests share one ``ray.init(num_cpus=2, include_dashboard=False)``; the backend then uses
that connection as it is (and a subprocess driver joins it by address).  Measured on the shared 2-core machine
(other engineers' jobs running): the file took 66 s at a load average of 10-12 (ray.init 13 s, the real run
21 s, the SIGINT test 18 s, the dying worker 7 s, the rest < 2 s) and ~100 s at 14-20.
"""

import json
import sys

import pytest

from splam_filter.core.errors import ConfigError, DependencyNotInstalled
from splam_filter.experiments.ray_backend import WORKER_ENV, RayBackend, RayConfig, import_ray, package_digest
from splam_filter.experiments.runner import InProcess, ProcessPool, execution_backend, run_specs
from splam_filter.experiments.spec import RunSpec
from splam_filter.experiments.store import ResultsStore, read_runs


# ------------------------------------------------------------------ without a Ray instance
@pytest.mark.parametrize("address", ["local", "auto", "10.0.0.5:6379", "ray://head.example:10001", "localhost:6379"])
def test_ray_addresses_are_accepted(address):
    assert RayConfig(address).address == address


@pytest.mark.parametrize("address", ["", "lokal", "ray://", "http://head:8265/x", "head", 6379])
def test_a_bad_ray_address_says_what_an_address_is(address):
    with pytest.raises(ConfigError, match="ray://HOST:PORT"):
        RayConfig(address)


def test_ray_config_checks_its_numbers():
    assert RayConfig("local", num_cpus=2).num_cpus == 2
    with pytest.raises(ConfigError, match="ray start --num-cpus"):
        RayConfig("auto", num_cpus=2)  # a cluster's nodes declare their own CPUs
    for bad in (dict(num_cpus=0), dict(max_retries=-1), dict(num_cpus=True)):
        with pytest.raises(ConfigError):
            RayConfig("local", **bad)


def test_the_backend_choice_is_one_function():
    assert execution_backend(0) == InProcess() and execution_backend(3) == ProcessPool(3)
    assert isinstance(execution_backend(None, "local"), RayBackend)
    assert "the Ray cluster at auto" in execution_backend(None, "auto").describe()
    with pytest.raises(ConfigError, match="choose one"):
        execution_backend(2, "local")
    with pytest.raises(ConfigError):
        ProcessPool(0)


def test_without_ray_the_error_names_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError, as when it is not installed
    with pytest.raises(DependencyNotInstalled, match=r"pip install 'splam_filter\[ray\]'"):
        import_ray()
    with pytest.raises(DependencyNotInstalled):  # from the runner too, and nothing is recorded
        run_specs([RunSpec(map="map1", seed=0)], ResultsStore(tmp_path, {"e": 1}), backend=RayBackend(RayConfig("local")))
    assert read_runs(tmp_path) == []
    from splam_filter.cli import main

    assert main(["eval", "--quick", "--ray", "local", "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()  # refused before any run


def test_an_address_where_nothing_answers_is_refused_before_ray_init():
    import socket
    import time

    from splam_filter.core.errors import RayClusterError

    class FakeRayNotConnected:  # a fake of the ray module: not initialised, and init must not be reached
        @staticmethod
        def is_initialized():
            return False

        @staticmethod
        def init(**kw):
            raise AssertionError("ray.init reached: it would retry an unreachable GCS for ~13 minutes")

    with socket.socket() as s:  # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.perf_counter()
    with pytest.raises(RayClusterError, match=f"nothing answers at 127.0.0.1:{port}"):
        RayBackend(RayConfig(f"127.0.0.1:{port}"))._connect(FakeRayNotConnected)
    assert time.perf_counter() - t0 < 15


def test_the_cli_refuses_a_bad_address_and_workers_with_ray(tmp_path, capsys):
    from splam_filter.cli import main

    assert main(["eval", "--quick", "--ray", "localhost", "--out", str(tmp_path / "o")]) == 2
    assert "is not a Ray address" in capsys.readouterr().err
    assert main(["eval", "--quick", "--ray", "local", "--workers", "2", "--out", str(tmp_path / "o")]) == 2
    assert "choose one" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ a local Ray instance
@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, runtime_env={"env_vars": dict(WORKER_ENV)},
             logging_level="WARNING")
    yield ray
    ray.shutdown()


@pytest.mark.slow
@pytest.mark.ray
def test_real_runs_through_ray_one_raising_are_stored_and_resume(local_ray, tmp_path):
    """The cheapest real run (map1, naive, 1 s limit: the initialisation manoeuvre alone, ~6 s simulated) and a
    real run that raises (q with a table file that is not a table: refused when the worker loads it) in one
    evaluation on Ray."""
    real = RunSpec(map="map1", scorer="naive", max_time_s=1.0)
    bad = tmp_path / "not_a_table.npz"
    bad.write_bytes(b"not a table")
    raising = RunSpec(map="map1", scorer="q", table=str(bad), max_time_s=1.0)
    backend = RayBackend(RayConfig("local"))
    assert backend._connect(local_ray) is False  # this process's connection is used as it is
    store = ResultsStore(tmp_path, {"e": 1})
    seen = []
    recs = {r["scorer"]: r for r in run_specs([real, raising], store, backend=backend,
                                              on_record=lambda r, n, t: seen.append((n, t)))}
    assert seen == [(1, 2), (2, 2)]  # the progress callback, as with the pool
    assert recs["q"]["outcome"] == "error" and recs["q"]["message"].startswith("QTableError: ")
    r = recs["naive"]
    assert r["outcome"] in ("slam_not_initialized", "time_limit", "slam_failed", "reached"), r["message"]
    assert r["key"] == real.key() and r["sim_time_s"] > 0 and r["generator"].startswith("Ruckig<GlobalBernstein")
    lines = [json.loads(x) for x in (tmp_path / "runs.jsonl").read_text().splitlines()]
    assert sorted(x["scorer"] for x in lines) == ["naive", "q"]
    assert run_specs([real, raising], ResultsStore(tmp_path, {"e": 1}), backend=backend) == []  # resume: nothing new
    assert local_ray.is_initialized()  # the backend did not close a connection it did not open


@pytest.mark.slow
@pytest.mark.ray
def test_a_ray_task_whose_worker_dies_is_an_error_and_the_eval_carries_on(local_ray, tmp_path):
    from splam_filter.testing.fake_runs import fake_run_exiting, fake_run_raising

    specs = [RunSpec(map="map1", scorer="q", seed=i, max_time_s=10.0) for i in range(3)]
    recs = {r["seed"]: r for r in run_specs(specs, ResultsStore(tmp_path / "dies", {"e": 1}),
                                            backend=RayBackend(RayConfig("local")), run_fn=fake_run_exiting)}
    assert sorted(recs) == [0, 1, 2]
    assert recs[1]["outcome"] == "error" and "worker process died" in recs[1]["message"]
    assert "tried 2 time(s)" in recs[1]["message"] and "WorkerCrashedError" in recs[1]["message"]
    assert recs[0]["outcome"] == "reached" and recs[2]["outcome"] == "reached"
    recs = {r["seed"]: r for r in run_specs(specs, ResultsStore(tmp_path / "raises", {"e": 1}),
                                            backend=RayBackend(RayConfig("local", max_retries=0)),
                                            run_fn=fake_run_raising)}
    assert recs[1]["outcome"] == "error" and "RuntimeError: fake failure in run seed 1" in recs[1]["message"]
    assert recs[0]["outcome"] == "reached" and recs[2]["outcome"] == "reached"
    assert len(read_runs(tmp_path / "raises")) == 3



@pytest.mark.slow
@pytest.mark.ray
def test_a_node_with_other_splam_filter_files_stops_the_eval_before_any_run(local_ray, tmp_path, monkeypatch):
    from splam_filter.core.errors import RayClusterError
    from splam_filter.experiments import ray_backend
    from splam_filter.testing.fake_runs import fake_run_record

    real = package_digest()
    monkeypatch.setattr(ray_backend, "package_digest", lambda: "0" * 64)  # this process now "holds other files"
    with pytest.raises(RayClusterError, match=r"other splam_filter files .*sha256 " + real[:12] + " vs 000000000000"):
        run_specs([RunSpec(map="map1", seed=0)], ResultsStore(tmp_path, {"e": 1}),
                  backend=RayBackend(RayConfig("local")), run_fn=fake_run_record)
    assert read_runs(tmp_path) == []


@pytest.mark.slow
@pytest.mark.ray
def test_sigint_to_a_ray_eval_cancels_it_and_leaves_a_resumable_file(local_ray, tmp_path):
    """Another driver joins the running instance by its HOST:PORT address (the cluster path), is interrupted
    after two records, and the same specs resume."""
    import signal
    import subprocess
    import time

    from splam_filter.testing.fake_runs import fake_run_record

    address = local_ray.get_runtime_context().gcs_address
    code = ("from splam_filter.experiments.spec import RunSpec; "
            "from splam_filter.experiments.store import ResultsStore; from splam_filter.experiments.runner import run_specs; "
            "from splam_filter.experiments.ray_backend import RayBackend, RayConfig; "
            "from splam_filter.testing.fake_runs import fake_run_slow; "
            "specs = [RunSpec(map='map1', seed=i, max_time_s=10.0) for i in range(8)]; "
            f"run_specs(specs, ResultsStore({str(tmp_path)!r}, {{'e': 1}}), backend=RayBackend(RayConfig({address!r})), "
            "run_fn=fake_run_slow)")
    # SIGINT as a terminal gives it: a shell runs background jobs with SIGINT ignored, and the child would inherit that
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while time.time() < deadline and len(read_runs(tmp_path)) < 2 and p.poll() is None:
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode != 0 and "KeyboardInterrupt" in err, err[-2000:]
    first = read_runs(tmp_path)
    assert 2 <= len(first) < 8 and all(r["outcome"] != "error" for r in first)  # nothing recorded as a failure
    assert local_ray.is_initialized()  # the interrupted driver left the instance it joined running
    new = run_specs([RunSpec(map="map1", seed=i, max_time_s=10.0) for i in range(8)], ResultsStore(tmp_path, {"e": 1}),
                    backend=RayBackend(RayConfig("local")), run_fn=fake_run_record)
    assert len(new) == 8 - len(first) and sorted(r["seed"] for r in read_runs(tmp_path)) == list(range(8))
