"""The gymnasium registration is import-light: registering pulls in neither MuJoCo nor the environment module."""

import subprocess
import sys


def test_importing_the_package_registers_the_env_without_importing_it():
    code = (
        "import sys, gymnasium, splam_filter.learning as L\n"
        "spec = gymnasium.spec(L.ENV_ID)\n"
        "assert spec.entry_point == 'splam_filter.learning.env:StepEnv', spec\n"
        "assert L.register_envs() and L.ENV_ID == 'splam_filter/StepEnv-v0'\n"  # idempotent
        "print(','.join(m for m in ('mujoco', 'cv2', 'splam_filter.learning.env', 'sklearn') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
