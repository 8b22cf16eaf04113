import contextlib
import io
import json
import os
import tempfile
from pathlib import Path

# Small dense problems: BLAS threads only fight over a shared machine's cores (some runs
# were 10-30x slower with them); set before numpy loads, inherited by subprocesses.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# A NaN or Infinity on its way into a JSON file fails the test that writes it (with its
# place), instead of becoming a null (io/writers.py json_text).
os.environ.setdefault("RWHE_STRICT_JSON", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

# rerun must never reach the network: its analytics are off by configuration, in a
# config folder of the test run's own that every subprocess inherits.
_CONFIG = Path(tempfile.mkdtemp(prefix="rwhe-test-config-"))
(_CONFIG / "rerun").mkdir()
(_CONFIG / "rerun" / "analytics.json").write_text(json.dumps(
    {"analytics_enabled": False, "analytics_id": "00000000000000000000000000000000",
     "metadata": {}, "config_file_path": str(_CONFIG / "rerun" / "analytics.json"),
     "data_dir_path": str(_CONFIG / "data" / "rerun" / "analytics")}))
os.environ["XDG_CONFIG_HOME"] = str(_CONFIG)
os.environ["XDG_DATA_HOME"] = str(_CONFIG / "data")

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "datasets" / "sample"
# RWHE_SHARED_DATASETS points elsewhere (a git worktree has no ../shared beside it).
SHARED_DATASETS = Path(os.environ.get("RWHE_SHARED_DATASETS", ROOT.parent / "shared" / "datasets"))


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def rendered_small(tmp_path_factory):
    """A small rendered 1-camera dataset, written once per session."""
    from rwhe_graph.sim.simulate import RenderConfig, write_rendered

    folder = tmp_path_factory.mktemp("rendered_small")
    cfg = RenderConfig(n_stops=12, n_cameras=1, image_size=(480, 360), pixel_noise=2.0,
                       robot_rotation_noise_deg=0.02, robot_translation_noise_mm=0.2, seed=11)
    write_rendered(cfg, folder)
    return folder


def run_cli(*args):
    """``rwhe ARGS`` in this process: (exit code, stdout, stderr)."""
    from rwhe_graph.app.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def error_line(code, err, *needles) -> str:
    """The contract for bad input: exit 2 and one ``rwhe: error:`` line holding each of
    ``needles``, no traceback; returns the line."""
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("rwhe: error:"), err
    assert "internal error" not in lines[0] and "Traceback" not in err, lines[0]
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]
