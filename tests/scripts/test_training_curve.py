"""scripts/training_curve.py on a training log of FakeStepEnv."""

import importlib.util
import json
from pathlib import Path

from splam_filter.learning.train import TrainConfig, train
from splam_filter.testing.fake_env import FakeStepEnv

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "training_curve.py"


def test_curve_per_exploitation_level(tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("training_curve", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    res = train(FakeStepEnv(fail_from_bin=12, max_steps=10), TrainConfig(random_episodes=4, episodes_per_epsilon=3))
    log = res.save(tmp_path / "train_log.json")
    assert mod.main([str(log), "--out-json", str(tmp_path / "c.json"), "--out-png", str(tmp_path / "c.png")]) == 0
    c = json.loads((tmp_path / "c.json").read_text())
    assert [r["level"] for r in c["levels"]] == ["random"] + [f"{e / 10:.1f}" for e in range(1, 10)]
    assert [r["episodes"] for r in c["levels"]] == [4] + [3] * 9
    rnd = c["levels"][0]
    want = [e.steps for e in res.episodes[:4]]
    assert rnd["steps_mean"] == sum(want) / 4 and c["steps"] == sum(e.steps for e in res.episodes)
    assert (tmp_path / "c.png").stat().st_size > 500 and "random" in capsys.readouterr().out
