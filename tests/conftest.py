import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("RERUN_ANALYTICS", "0")

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "datasets" / "sample"
SHARED_DATASETS = ROOT.parent / "shared" / "datasets"


@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def rendered_small(tmp_path_factory):
    """A small rendered 1-camera dataset, written once per session."""
    from rwhe_graph.simulate import RenderConfig, write_rendered

    folder = tmp_path_factory.mktemp("rendered_small")
    cfg = RenderConfig(n_stops=12, n_cameras=1, image_size=(480, 360), pixel_noise=2.0,
                       robot_rotation_noise_deg=0.02, robot_translation_noise_mm=0.2, seed=11)
    write_rendered(cfg, folder)
    return folder
