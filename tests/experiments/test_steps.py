"""eval steps (experiments/steps.py): the summary by hand, the runner on FakeStepEnv (same starts across scorers,
resume, budget, refusal of another config), the report and its PNG, and one tiny real run through the CLI."""

import json
import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, ResultsMismatchError, UnknownNameError
from splam_filter.experiments.steps import StepsConfig, paired_vs, render_steps_report, run_steps, summarise
from splam_filter.testing.fake_env import FakeStepEnv


def _rec(scorer, episode, steps, termination=None, truncation=None, distance=None, no_safe=0, reason=None):
    return {"scorer": scorer, "episode": episode, "steps": steps, "termination": termination, "truncation": truncation,
            "distance_m": float(steps if distance is None else distance), "no_safe_steps": no_safe,
            "failure_reason": reason, "threshold": 1.5, "table": "t"}


def test_paired_differences_with_the_bare_walk_by_hand():
    base = [_rec("naive", e, n) for e, n in enumerate((2, 5, 7, 3, 4, 6))]
    q = [_rec("q", e, n, truncation="max_steps" if n == 30 else None) for e, n in enumerate((12, 5, 30, 8, 9))]
    v = paired_vs(base + q + [_rec("svm", 9, 1)], "naive", ("naive", "q", "svm"))
    assert list(v) == ["q"]  # svm has no episode in common with naive
    d = [10, 0, 23, 5, 5]
    assert v["q"]["episodes"] == 5 and v["q"]["mean_difference"] == pytest.approx(np.mean(d))
    assert (v["q"]["wins"], v["q"]["ties"], v["q"]["losses"]) == (4, 1, 0)
    assert v["q"]["sign_test_p"] == pytest.approx(2 / 16)  # 4 of 4 non-tied: 2 * 0.5^4
    lo, hi = v["q"]["ci95"]
    assert 0 <= lo < np.mean(d) < hi <= 23 and v["q"]["capped_pairs"] == 1
    assert paired_vs(base + q, "naive", ("q",), seed=0) == paired_vs(base + q, "naive", ("q",), seed=0)  # seeded


def test_summary_counts_and_statistics_by_hand():
    recs = [_rec("q", 1, 30, truncation="max_steps"), _rec("q", 0, 4, "slam_failure", reason="lost", no_safe=2),
            _rec("q", 2, 8, "slam_failure", reason="step_translation_error", distance=7.5),
            _rec("naive", 0, 2, "slam_failure", reason="lost"), _rec("naive", 1, 3, "collision")]
    s = summarise(recs, planned={"q": 10, "naive": 10, "svm": 10}, scorers=("naive", "q", "svm"))
    assert list(s) == ["naive", "q", "svm"]
    q = s["q"]
    assert q["episodes"] == 3 and q["planned"] == 10 and q["episode_indices"] == [0, 1, 2]
    assert q["steps_mean"] == pytest.approx(14.0) and q["steps_min"] == 4 and q["steps_max"] == 30
    assert q["steps_std"] == pytest.approx(math.sqrt(((4 - 14) ** 2 + (30 - 14) ** 2 + (8 - 14) ** 2) / 2))
    assert q["steps_sem"] == pytest.approx(q["steps_std"] / math.sqrt(3))
    assert q["slam_failures"] == 2 and q["capped"] == 1 and q["collisions"] == 0 and q["no_safe_steps"] == 2
    assert q["failure_reasons"] == {"lost": 1, "step_translation_error": 1}
    assert q["distance_m"] == pytest.approx(41.5) and q["distance_per_failure_m"] == pytest.approx(41.5 / 2)
    n = s["naive"]
    assert n["slam_failures"] == 1 and n["collisions"] == 1 and n["distance_per_failure_m"] == pytest.approx(5.0)
    sv = s["svm"]  # planned, nothing finished: counts 0, statistics None (never extrapolated)
    assert sv["episodes"] == 0 and sv["steps_mean"] is None and sv["distance_per_failure_m"] is None
    one = summarise([_rec("n3d", 0, 5, truncation="max_steps")])["n3d"]
    assert one["steps_std"] is None and one["distance_per_failure_m"] is None and one["capped"] == 1


def test_config_is_validated():
    with pytest.raises(UnknownNameError, match="naive, n3d, svm, nbv, q"):
        StepsConfig(scorers=("naive", "ppo"))
    for bad in (dict(episodes=0), dict(max_steps=True), dict(seed=-1), dict(scorers=("q", "q")), dict(scorers=())):
        with pytest.raises(ConfigError):
            StepsConfig(**bad)
    with pytest.raises(UnknownNameError):
        StepsConfig(camera="huge")
    assert StepsConfig().scorers == ("naive", "n3d", "svm", "nbv", "q") and StepsConfig().episodes == 10


def _fake(cfg):
    return FakeStepEnv(fail_from_bin=12, max_steps=cfg.max_steps)


def test_runner_same_starts_across_scorers_resume_and_refusal(tmp_path):
    cfg = StepsConfig(scorers=("naive", "q", "svm", "nbv"), episodes=3, max_steps=6)
    out = tmp_path / "o"
    lines = []
    new = run_steps(cfg, out, env_factory=_fake, printer=lines.append)
    assert len(new) == 12 and len(lines) == 12
    assert [(r["episode"], r["scorer"]) for r in new] == [(i, s) for i in range(3) for s in cfg.scorers]
    for i in range(3):  # every scorer starts episode i from the same seeded reset
        assert len({r["env_seed"] for r in new if r["episode"] == i}) == 1
    assert len({r["env_seed"] for r in new}) == 3
    for r in new:
        assert 1 <= r["steps"] <= 6 and r["outcome"] in ("slam_failure", "max_steps")
        assert r["git_commit"] and r["seed"] == 2
    q = [r for r in new if r["scorer"] == "q"]
    assert q[0]["table"].startswith("shipped own_fast") and q[0]["threshold"] < 0
    assert [r for r in new if r["scorer"] == "svm"][0]["table"].startswith("shipped svm_own_fast.npz")
    conf = json.loads((out / "config.json").read_text())
    assert set(conf["artifacts_sha256"]) == {"q (shipped)", "svm (shipped)", "nbv (shipped)"}
    assert conf["planned"] == {"naive": 3, "q": 3, "svm": 3, "nbv": 3}
    nbv = [r for r in new if r["scorer"] == "nbv"]  # the fake has no perception: NBV scores 0, below its threshold
    assert nbv[0]["table"].startswith("shipped nbv_own_fast.json") and all(r["no_safe_steps"] == r["steps"] for r in nbv)
    assert run_steps(cfg, out, env_factory=_fake) == []  # resumed: nothing left
    assert len((out / "runs.jsonl").read_text().splitlines()) == 12
    with pytest.raises(ResultsMismatchError, match="max_steps"):
        run_steps(StepsConfig(scorers=("naive", "q", "svm", "nbv"), episodes=3, max_steps=7), out, env_factory=_fake)
    # the same seed reproduces the same episodes in a fresh folder
    again = run_steps(cfg, tmp_path / "o2", env_factory=_fake)
    strip = lambda rs: [{k: v for k, v in r.items() if k not in ("wall_time_s", "load_avg")} for r in rs]  # noqa: E731
    assert strip(again) == strip(new)


def test_a_time_budget_stops_between_episodes_and_the_rest_resumes(tmp_path):
    cfg = StepsConfig(scorers=("naive", "q"), episodes=2, max_steps=4)
    lines = []
    first = run_steps(cfg, tmp_path, env_factory=_fake, max_minutes=1e-9, printer=lines.append)
    assert len(first) == 1 and "resume" in lines[-1]
    rest = run_steps(cfg, tmp_path, env_factory=_fake)
    assert len(rest) == 3 and {(r["scorer"], r["episode"]) for r in first + rest} == {
        (s, i) for s in ("naive", "q") for i in range(2)}


def test_report_renders_a_table_and_a_bar_chart_with_partial_counts(tmp_path):
    from splam_filter.experiments.report import render_report

    cfg = StepsConfig(scorers=("naive", "q"), episodes=3, max_steps=5)
    run_steps(cfg, tmp_path, env_factory=_fake, max_minutes=1e-9)  # one episode of naive only
    text = render_report(tmp_path)
    assert "Steps till SLAM failure" in text and "| naive |" in text and "| q |" in text
    assert "1 of 3 planned" in text and "0 of 3 planned" in text
    png = tmp_path / "steps.png"
    assert png.exists() and png.stat().st_size > 500
    from PIL import Image

    a = np.asarray(Image.open(png).convert("RGB"))
    assert (a != 255).any(axis=2).sum() > 1000  # axes, a bar and labels drawn


@pytest.mark.slow
def test_a_real_tiny_eval_steps_end_to_end(tmp_path, capsys):
    """One episode, naive and q, one step each, in training with own SLAM: records, report, PNG, resume."""
    from splam_filter.cli import main

    out = tmp_path / "steps"
    args = ["eval", "steps", "--runs", "1", "--scorer", "naive,q", "--max-steps", "1", "--out", str(out)]
    assert main(args) == 0
    recs = [json.loads(x) for x in (out / "runs.jsonl").read_text().splitlines()]
    assert sorted(r["scorer"] for r in recs) == ["naive", "q"] and {r["episode"] for r in recs} == {0}
    assert len({r["env_seed"] for r in recs}) == 1
    for r in recs:
        assert r["steps"] == 1 and r["outcome"] in ("slam_failure", "max_steps", "collision", "no_valid_action")
        assert r["odometry_error_m"] is not None and r["odometry_error_m"] >= 0
    assert (out / "steps.png").exists() and "| q |" in (out / "report.md").read_text()
    printed = capsys.readouterr().out
    assert "eval steps: 2 new episodes" in printed
    assert main(args) == 0
    assert len((out / "runs.jsonl").read_text().splitlines()) == 2  # resumed, nothing re-run


@pytest.mark.parametrize("args,text", [(["--task", "default"], "navigation flag"), (["--workers", "2"], "one process"),
                                       (["--map", "map1,map2"], "one map"), (["--scorer", "ppo"], "naive, n3d")])
def test_eval_steps_refuses_flags_it_cannot_honour(tmp_path, capsys, args, text):
    from splam_filter.cli import main

    assert main(["eval", "steps", *args, "--out", str(tmp_path / "o")]) == 2
    assert text in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
