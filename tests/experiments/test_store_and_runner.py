"""The results folder and the runner: resume, config refusal, errors and dead workers recorded, torn lines."""

import json

import pytest

from splam_filter.core.errors import ResultsMismatchError
from splam_filter.experiments.named import ExperimentConfig, Group, plan_experiment
from splam_filter.experiments.runner import run_experiment, run_specs
from splam_filter.experiments.spec import RunSpec
from splam_filter.experiments.store import ResultsStore, read_runs
from splam_filter.testing import fake_runs
from splam_filter.testing.fake_runs import fake_run_exiting, fake_run_raising, fake_run_record


def specs(n=3):
    return [RunSpec(map="map1", scorer="q", seed=i, max_time_s=10.0) for i in range(n)]


def executions(log):
    return log.read_text().splitlines() if log.exists() else []


@pytest.fixture
def run_log(tmp_path, monkeypatch):
    log = tmp_path / "executed.txt"
    monkeypatch.setenv(fake_runs.LOG_ENV, str(log))
    return log


def test_each_record_is_one_json_line_with_the_spec_key(tmp_path, run_log):
    store = ResultsStore(tmp_path / "out", {"experiment": "x"})
    new = run_specs(specs(2), store, workers=0, run_fn=fake_run_record)
    lines = (tmp_path / "out" / "runs.jsonl").read_text().splitlines()
    assert len(lines) == 2 and [json.loads(x)["key"] for x in lines] == [s.key() for s in specs(2)]
    assert [r["seed"] for r in new] == [0, 1]
    assert json.loads((tmp_path / "out" / "config.json").read_text()) == {"experiment": "x"}


def test_resume_runs_nothing_that_finished(tmp_path, run_log):
    out = tmp_path / "out"
    run_specs(specs(2), ResultsStore(out, {"e": 1}), workers=0, run_fn=fake_run_record)
    assert len(executions(run_log)) == 2
    again = run_specs(specs(2), ResultsStore(out, {"e": 1}), workers=0, run_fn=fake_run_record)
    assert again == [] and len(executions(run_log)) == 2  # 0 new runs executed
    more = run_specs(specs(3), ResultsStore(out, {"e": 1}), workers=0, run_fn=fake_run_record)
    assert [r["seed"] for r in more] == [2] and len(read_runs(out)) == 3


def test_another_config_is_refused_with_the_difference(tmp_path):
    ResultsStore(tmp_path, {"experiment": {"runs": 10}, "machine": "a"})
    ResultsStore(tmp_path, {"experiment": {"runs": 10}, "machine": "b"})  # the machine may differ
    with pytest.raises(ResultsMismatchError, match="experiment") as e:
        ResultsStore(tmp_path, {"experiment": {"runs": 15}})
    assert "15" in str(e.value) and "10" in str(e.value)


def test_a_torn_last_line_is_dropped_and_appends_stay_valid(tmp_path, run_log):
    store = ResultsStore(tmp_path, {"e": 1})
    run_specs(specs(1), store, workers=0, run_fn=fake_run_record)
    with open(tmp_path / "runs.jsonl", "a") as f:
        f.write('{"key": "half a reco')  # killed mid-write
    assert len(read_runs(tmp_path)) == 1
    store = ResultsStore(tmp_path, {"e": 1})
    run_specs(specs(2), store, workers=0, run_fn=fake_run_record)
    lines = (tmp_path / "runs.jsonl").read_text().splitlines()
    assert len(lines) == 2 and all(json.loads(x) for x in lines)


def test_a_raising_run_is_an_error_record_and_the_eval_carries_on(tmp_path, run_log):
    store = ResultsStore(tmp_path, {"e": 1})
    recs = {r["seed"]: r for r in run_specs(specs(3), store, workers=0, run_fn=fake_run_raising)}
    assert recs[1]["outcome"] == "error" and "RuntimeError: fake failure in run seed 1" in recs[1]["message"]
    assert recs[0]["outcome"] == "reached" and recs[2]["outcome"] == "reached"


@pytest.mark.slow
def test_a_worker_that_dies_is_recorded_and_the_others_finish(tmp_path, run_log):
    store = ResultsStore(tmp_path, {"e": 1})
    recs = run_specs(specs(4), store, workers=2, run_fn=fake_run_exiting)
    by_seed = {r["seed"]: r for r in recs}
    assert sorted(by_seed) == [0, 1, 2, 3] and len(recs) == 4
    assert by_seed[1]["outcome"] == "error" and "worker process died" in by_seed[1]["message"]
    assert all(by_seed[s]["outcome"] != "error" for s in (0, 2, 3))
    assert len(read_runs(tmp_path)) == 4


@pytest.mark.slow
def test_records_do_not_depend_on_the_number_of_workers(tmp_path):
    def strip(rs):
        return sorted((json.dumps({k: v for k, v in r.items() if k != "wall_time_s"}, sort_keys=True) for r in rs))

    a = run_specs(specs(4), ResultsStore(tmp_path / "a", {"e": 1}), workers=0, run_fn=fake_run_record)
    b = run_specs(specs(4), ResultsStore(tmp_path / "b", {"e": 1}), workers=2, run_fn=fake_run_record)
    assert strip(a) == strip(b)


def test_run_experiment_writes_the_resolved_config_and_resumes(tmp_path, run_log, capsys):
    cfg = ExperimentConfig("t", (Group(("map1",), scorers=("naive", "q")),), runs=2, max_time_s=10.0, rrd=False)
    plan = plan_experiment(cfg, tmp_path)
    assert len(plan.specs) == 4
    run_experiment(plan, tmp_path, workers=0, run_fn=fake_run_record, progress=False)
    conf = json.loads((tmp_path / "config.json").read_text())
    assert conf["experiment"]["runs"] == 2 and conf["n_runs"] == 4
    out = capsys.readouterr().out
    assert out.count("table: reward prior") == 2  # the two q runs say so
    assert run_experiment(plan, tmp_path, workers=0, run_fn=fake_run_record, progress=False) == []
    assert len(executions(run_log)) == 4
    with pytest.raises(ResultsMismatchError):
        run_experiment(plan_experiment(ExperimentConfig("t", cfg.groups, runs=3, rrd=False), tmp_path), tmp_path,
                       workers=0, run_fn=fake_run_record, progress=False)


def test_ctrl_c_leaves_a_valid_resumable_file(tmp_path, run_log):
    calls = []

    def interrupting(spec):  # in-process: the second run is interrupted as by Ctrl-C
        calls.append(spec.seed)
        if spec.seed == 1:
            raise KeyboardInterrupt
        return fake_run_record(spec)

    with pytest.raises(KeyboardInterrupt):
        run_specs(specs(3), ResultsStore(tmp_path, {"e": 1}), workers=0, run_fn=interrupting)
    assert [r["seed"] for r in read_runs(tmp_path)] == [0]  # the interrupted run is not recorded
    new = run_specs(specs(3), ResultsStore(tmp_path, {"e": 1}), workers=0, run_fn=fake_run_record)
    assert [r["seed"] for r in new] == [1, 2]


@pytest.mark.slow
def test_sigint_to_a_pooled_eval_stops_it_and_leaves_a_resumable_file(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    code = ("import sys; from splam_filter.experiments.spec import RunSpec; "
            "from splam_filter.experiments.store import ResultsStore; from splam_filter.experiments.runner import run_specs; "
            "from splam_filter.testing.fake_runs import fake_run_slow; "
            "specs = [RunSpec(map='map1', seed=i, max_time_s=10.0) for i in range(8)]; "
            f"run_specs(specs, ResultsStore({str(tmp_path)!r}, {{'e': 1}}), workers=2, run_fn=fake_run_slow)")
    # SIGINT as a terminal gives it: a shell runs background jobs with SIGINT ignored, and the child would inherit that
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while time.time() < deadline and len(read_runs(tmp_path)) < 2:
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode != 0 and "KeyboardInterrupt" in err
    first = read_runs(tmp_path)
    assert 2 <= len(first) < 8 and all(r["outcome"] != "error" for r in first)  # nothing recorded as a failure
    new = run_specs([RunSpec(map="map1", seed=i, max_time_s=10.0) for i in range(8)], ResultsStore(tmp_path, {"e": 1}),
                    workers=0, run_fn=fake_run_record)
    assert len(new) == 8 - len(first) and sorted(r["seed"] for r in read_runs(tmp_path)) == list(range(8))


def _children(pid: int) -> set[int]:
    import glob

    out = set()
    for st in glob.glob("/proc/[0-9]*/stat"):
        try:
            f = open(st).read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(f[1]) == pid:
            out.add(int(st.split("/")[2]))
    return out


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_a_killed_pooled_eval_leaves_no_worker_running(tmp_path, sig):
    """SIGTERM is handled as Ctrl-C (the workers are stopped, finished runs stay); SIGKILL cannot be handled,
    and the kernel's parent-death signal stops the workers (Linux).  Before, both left the workers running the
    queue on their own."""
    import os
    import signal
    import subprocess
    import sys
    import time

    if not sys.platform.startswith("linux"):
        pytest.skip("parent-death signals and /proc are Linux's")
    code = ("import sys; from splam_filter.experiments.spec import RunSpec; "
            "from splam_filter.experiments.store import ResultsStore; from splam_filter.experiments.runner import run_specs; "
            "from splam_filter.testing.fake_runs import fake_run_slow; "
            "specs = [RunSpec(map='map1', seed=i, max_time_s=10.0) for i in range(8)]; "
            f"run_specs(specs, ResultsStore({str(tmp_path)!r}, {{'e': 1}}), workers=2, run_fn=fake_run_slow)")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(read_runs(tmp_path)) < 1:
        time.sleep(0.2)
    workers = _children(p.pid)  # the spawned workers (and the resource tracker)
    assert workers, "the eval started no worker process"
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=60)
    if sig == "SIGTERM":
        assert "KeyboardInterrupt" in err and "SIGTERM" in err
    deadline = time.time() + 20
    while time.time() < deadline:
        alive = set()
        for w in workers:
            try:
                stat = open(f"/proc/{w}/stat").read().rsplit(")", 1)[1].split()
                if stat[0] != "Z":
                    alive.add(w)
            except OSError:
                pass
        if not alive:
            break
        time.sleep(0.2)
    assert not alive, f"worker processes {sorted(alive)} outlived the killed eval"
    n = len(read_runs(tmp_path))
    time.sleep(5)  # nothing more is written once it is stopped
    assert len(read_runs(tmp_path)) == n < 8


def test_a_folder_from_before_placement_jitter_is_refused_not_mixed(tmp_path):
    from splam_filter.experiments.runner import experiment_config

    plan = plan_experiment(ExperimentConfig("x", (Group(("map1",), scorers=("naive",)),), runs=1), tmp_path / "plan")
    cfg = experiment_config(plan)
    assert cfg["start_placement"] == [(0.05, 3.0)]
    old = {k: v for k, v in cfg.items() if k != "start_placement"}
    ResultsStore(tmp_path, old)
    with pytest.raises(ResultsMismatchError, match="start_placement"):
        ResultsStore(tmp_path, cfg)
