"""The shipped Q table (core/shipped.py): it loads, says what it is, and has a threshold for own SLAM."""

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, QTableError
from splam_filter.core.qtable import SHAPE, QTable
from splam_filter.core.shipped import default_table, default_threshold, shipped_table_path


def test_the_shipped_table_is_learned_and_described():
    t = default_table()
    assert t.array.shape == SHAPE and np.all(np.isfinite(t.array))
    assert t.visits is not None and int((t.visits > 0).sum()) > 100  # learned from data, not a prior
    assert t.provenance.startswith("learned")
    m = t.metadata
    assert m["map"] == "training" and m["slam_backend"] == "own"
    assert m["camera_profile"]["name"] == "fast" and m["camera_profile"]["width_px"] == 320
    assert m["n3d_config"]["max_range_m"] == 10.0  # the N3D rule the transitions were predicted with
    assert m["gamma"] == 0.5 and m["alpha"] == 0.1
    assert not np.allclose(t.array, QTable.from_reward_prior().array)
    th = default_threshold("own", t)
    assert np.isfinite(th) and t.array.min() <= th <= t.array.max()


def test_backends_without_a_threshold_and_unknown_names_are_refused():
    with pytest.raises(QTableError, match="orbslam3"):
        default_threshold("orbslam3")
    with pytest.raises(ConfigError, match="own_fast"):
        shipped_table_path("nope")


def test_a_transferred_threshold_warns():
    with pytest.warns(UserWarning, match="assumed, not measured"):
        th = default_threshold("orbslam3", transfer_from="own")
    assert th == default_threshold("own")
