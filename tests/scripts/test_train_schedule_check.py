"""scripts/train_schedule_check.py: the training log's per-step / per-reset split and its schedules replayed."""

import json


def test_rounds_wait_for_their_longest_episode_and_a_pipeline_does_not(load_script):
    mod = load_script("train_schedule_check")
    times = [10.0, 1.0, 10.0, 1.0]
    # rounds of 2 on 2 workers: each round lasts its longer episode
    assert mod.rounds_wall_s(times, 2, 2) == 20.0
    # one round of all 4: greedy dispatch, 10 | 1 -> 1+10 = 11, then 1 on the first free (10): 11
    assert mod.rounds_wall_s(times, 4, 2) == 11.0
    assert mod.rounds_wall_s(times, 1, 2) == 22.0  # one at a time
    # lag 3: episode 3 needs only episode 0 merged; lag 1 is strictly sequential
    assert mod.pipeline_wall_s(times, 1, 2) == 22.0
    # 0: w0 0-10; 1: w1 0-1; 2: w1 1-11; 3 needs episode 0 (done at 10): w0 10-11 -- where rounds of 2 take 20
    assert mod.pipeline_wall_s(times, 3, 2) == 11.0
    assert mod.pipeline_wall_s(times, 2, 2) == 20.0  # 2 needs 0 (10): 10-20 on w1; 3 needs 1: w0 10-11
    assert mod.pipeline_wall_s([], 2, 2) == 0.0


def test_check_fits_seconds_per_step_and_per_reset(load_script, tmp_path):
    mod = load_script("train_schedule_check")
    eps = [{"steps": s, "wall_s": 2.0 * s + 5.0} for s in (3, 10, 1, 25, 7, 12)]
    log = {"episodes": eps, "workers": 2, "config": {"round_episodes": 2}, "wall_s_total": 99.0}
    res = mod.check(log)
    assert res["fit"]["s_per_step"] == 2.0 and res["fit"]["s_per_reset"] == 5.0
    assert res["replayed_min"]["floor_no_idle"] == round(sum(e["wall_s"] for e in eps) / 2 / 60, 1)
    p = tmp_path / "log.json"
    p.write_text(json.dumps(log))
    assert mod.main(["--log", str(p), "--out", str(tmp_path / "o.json")]) == 0
    assert json.loads((tmp_path / "o.json").read_text())["steps"] == 58
