"""Smoke test of examples/06_train_q_table.py with a tiny budget (1 episode of at most 2 steps, own SLAM)."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "06_train_q_table.py"


@pytest.mark.slow
def test_train_example_writes_table_and_log(tmp_path, capsys):
    from splam_filter.core.qtable import QTable

    spec = importlib.util.spec_from_file_location("example06", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["example06"] = mod
    spec.loader.exec_module(mod)
    assert mod.main(["--episodes", "1", "--max-steps", "2", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "StepEnv map='training'" in out and "episode   0" in out
    log = json.loads((tmp_path / "train_log.json").read_text())
    assert len(log["episodes"]) == 1 and 1 <= log["episodes"][0]["steps"] <= 2
    table = QTable.load(tmp_path / "qtable.npz")
    assert table.provenance.startswith("learned:") and (table.array != 0).sum() >= 1
