"""ruff over the whole tree (rules in pyproject.toml), so the README's test command lints too."""

import subprocess
import sys

from conftest import ROOT


def test_ruff_passes():
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", str(ROOT)],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
