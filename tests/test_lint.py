"""ruff over the whole tree (rules in pyproject.toml), so the README's test command lints too."""

import subprocess
import sys

from conftest import ROOT


def test_ruff_passes():
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", str(ROOT)],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_only_frames_branches_on_the_mount():
    """frames.py is the one module that knows which frames the paper's symbols are."""
    import re

    pattern = re.compile(r"mount\s*[!=]=|mount\.name\s*[!=]=|[!=]=\s*[\"']eye-(in|to)-hand|"
                         r"[\"']eye-(in|to)-hand[\"']\s*[!=]=|mount\s+in\s*\(")
    offenders = [f"{path.relative_to(ROOT)}:{n}" for path in (ROOT / "rwhe_graph").rglob("*.py")
                 if path.name != "frames.py"
                 for n, line in enumerate(path.read_text().splitlines(), 1)
                 if pattern.search(line)]
    assert not offenders, offenders


def test_every_subpackage_is_packaged():
    """The wheel holds every package folder (an explicit list once left out methods/,
    readers/ and targets/: an installed, not editable, copy failed on import)."""
    import fnmatch
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = config["tool"]["setuptools"]["packages"]["find"]["include"]
    folders = [p.parent.relative_to(ROOT) for top in ("rwhe_graph", "factors")
               for p in (ROOT / top).rglob("__init__.py")]
    assert len(folders) >= 5
    for folder in folders:
        name = ".".join(folder.parts)
        assert any(fnmatch.fnmatch(name, pattern) for pattern in patterns), name
