"""The examples run as a user runs them, and check their own results against the truth."""

import subprocess
import sys

from conftest import ROOT


def test_mobile_manipulator_recovers_camera_T_hand_within_3_sigma():
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "mobile_manipulator.py")],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    # The example asserts its camera_T_hand error is inside 3 sigma on every axis.
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "camera_T_hand error" in proc.stdout and "1-sigma (ISAM2)" in proc.stdout
