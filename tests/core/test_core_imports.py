import subprocess
import sys


def test_filter_modules_import_numpy_only():
    code = (
        "import sys\n"
        "import splam_filter.core.filter, splam_filter.core.wrapper, splam_filter.core.features, splam_filter.core.steps, "
        "splam_filter.core.recovery, "
        "splam_filter.core.scorers, splam_filter.core.qtable\n"
        "heavy = [m for m in ('scipy', 'cv2', 'mujoco', 'casadi', 'ompl', 'ruckig', 'rerun', 'sklearn', 'gymnasium') "
        "if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"core imported heavy modules: {out.stdout.strip()}"
