"""The README's Python examples run as written, from the project's root."""

import re
import subprocess
import sys

import pytest
from conftest import ROOT


def _python_blocks():
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_has_python_examples():
    assert len(_python_blocks()) >= 3


@pytest.mark.parametrize("index", range(3))
def test_readme_python_example_runs(index):
    code = _python_blocks()[index]
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr


def test_help_shows_the_public_names():
    import pydoc

    import rwhe_graph

    text = pydoc.render_doc(rwhe_graph, renderer=pydoc.plaintext)
    for name in rwhe_graph.__all__:
        if name != "__version__":
            assert name in text, name
    for name in ("calibrate", "load_dataset", "Result", "Problem", "Chessboard"):
        assert getattr(rwhe_graph, name).__doc__, name
    # The graph-building names live in one subpackage (issue 19).
    import rwhe_graph.graph

    for name in ("add_loop_factors", "add_reprojection_factors"):
        assert getattr(rwhe_graph.graph, name).__doc__, name
