"""splam_filter.demo's machine record: what every results file says about where it was computed."""

import numpy as np

from splam_filter.demo import NUMERIC_PACKAGES, machine_info, package_versions


def test_machine_info_names_the_numeric_package_versions():
    v = package_versions()
    assert set(v) == set(NUMERIC_PACKAGES) and v["numpy"] == np.__version__
    m = machine_info()
    assert m["packages"] == v and m["cpus"] >= 1 and m["python"].count(".") == 2
