"""Issue 20's lenient or misleading readings (items 4, 6 and 7), through the CLI in a
process of its own (rwhe_graph.app.cli.main per case, the libraries loaded once, every
case of this module in one run): a lone surrogate or identical views that ended in an
internal error; outputs written into a dataset folder; duplicate keys, contradicting
poses, booleans in numbers, free-text units, NUL bytes, YAML 1.1 number forms, names in
two Unicode forms, an empty -o, a ground truth with an unknown entry.  Each is one
``rwhe: error:`` line that names the file and the field, or, where the input is fine, a
run that reads it right."""

import json
import shutil
from pathlib import Path

import fuzzing
import hostile
import numpy as np
import pytest
from conftest import error_line

#: Refused cases: name -> (what makes the dataset from the seeds, needles of the line).
REFUSED = {}
#: Cases that must run (exit 0): name -> what makes the dataset.
READ = {}


def refused(name, *needles):
    def register(make):
        REFUSED[name] = (make, needles)
        return make
    return register


def _edit(path: Path, change):
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def _replace(path: Path, old: str, new: str, count: int = -1):
    path.write_text(path.read_text().replace(old, new, count))


def _visp_value(folder: Path, token: str) -> Path:
    """ViSP's pose file of stop 2 with its first value written as ``token``."""
    path = folder / "pose_rPe_2.yaml"
    lines = path.read_text().splitlines()
    lines[3] = f"  - [{token}]"
    path.write_text("\n".join(lines) + "\n")
    return folder


# -- item 4: a lone surrogate, identical views ------------------------------------------

@refused("surrogate-units", "dataset.json", "units", "lone surrogate")
def _(copy):
    folder = copy("poses")
    _replace(folder / "dataset.json", '"units": "mm"', '"units": "\\ud800"')
    return folder


@refused("surrogate-name", "dataset.json", "cameras[0].name", "lone surrogate")
def _(copy):
    folder = copy("poses")
    _replace(folder / "dataset.json", '"camera0"', '"cam\\udfffera"')
    return folder


@refused("surrogate-yaml", "pose_rPe_2.yaml", "line 3")  # libyaml refuses the escape
def _(copy):
    folder = copy("visp")
    _replace(folder / "pose_rPe_2.yaml", "data:", 'note: "\\ud800"\ndata:')
    return folder


@refused("integer-of-5000-digits", "dataset.json", "hand_T_base", "infinite")
def _(copy):
    """Python's own limit on an integer's digits raised a ValueError: an internal error."""
    folder = copy("poses")
    _edit(folder / "dataset.json", lambda doc: doc["stops"][0]["hand_T_base"][0].__setitem__(
        0, "BIG"))
    _replace(folder / "dataset.json", '"BIG"', "1" + "0" * 5000)
    return folder


@refused("identical-images", "camera0", "same pixels", "copies of one image")
def _(copy):
    """calibrateCamera / the closed form's "determinant(R) is null" as an internal error."""
    folder = copy("paper")
    for image in sorted((folder / "images" / "camera0").iterdir())[1:]:
        shutil.copy(folder / "images" / "camera0" / "000.png", image)
    return folder


@refused("same-board-pose", "board poses do not change", "own image (or camera_T_world)")
def _(copy):
    folder = copy("poses")
    _edit(folder / "dataset.json", lambda d: [s.update(camera_T_world=d["stops"][0][
        "camera_T_world"]) for s in d["stops"]])
    return folder


# -- item 7: strictness at parse time ---------------------------------------------------

@refused("duplicate-json-key", "dataset.json", "'hand_T_base' appears twice", "line 18")
def _(copy):
    """Two different hand_T_base in one stop: the second was taken."""
    folder = copy("poses")
    _replace(folder / "dataset.json", '"hand_T_base"', '"hand_T_base": [[1, 0, 0, 5],'
             ' [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], "hand_T_base"', 1)
    return folder


@refused("duplicate-yaml-key", "pose_rPe_2.yaml", "'rows' appears twice", "line")
def _(copy):
    folder = copy("visp")
    _replace(folder / "pose_rPe_2.yaml", "data:", "rows: 6\ndata:")
    return folder


@refused("contradicting-poses", "stops[2]", "hand_T_base and base_T_hand give different")
def _(copy):
    folder = copy("poses")

    def both(doc):
        stop = doc["stops"][2]
        stop["base_T_hand"] = np.linalg.inv(np.array(stop["hand_T_base"])).tolist()
        stop["base_T_hand"][1][3] += 3.0
    _edit(folder / "dataset.json", both)
    return folder


@refused("boolean-in-a-matrix", "stops[1].hand_T_base", "boolean")
def _(copy):
    """``true`` was read as 1."""
    folder = copy("poses")
    _edit(folder / "dataset.json", lambda d: d["stops"][1]["hand_T_base"][3].__setitem__(3, True))
    return folder


@refused("free-text-units", "dataset.json", "units", "'furlongs'", "m, cm, mm, in")
def _(copy):
    folder = copy("poses")
    _edit(folder / "dataset.json", lambda d: d.update(units="furlongs"))
    return folder


@refused("nul-in-poses-csv", "poses.csv", "NUL", "line 4")
def _(copy):
    folder = copy("csv")
    lines = (folder / "poses.csv").read_text().splitlines()
    lines[3] = lines[3].replace(",", ",\x00", 1)
    (folder / "poses.csv").write_text("\n".join(lines) + "\n")
    return folder


for _token in ("1_0", "0x10", "1:30", "0o17", "017"):
    # 1_0 was read as 10 m; 0x10 and 1:30 ended in "information matrix is singular"
    refused(f"yaml-number-{_token}", "pose_rPe_2.yaml", "data[0]", _token)(
        lambda copy, token=_token: _visp_value(copy("visp"), token))


# -- item 6: names that are no single path part -----------------------------------------

@refused("camera-named-dots", "dataset.json", "cameras[0].name", "'..'")
def _(copy):
    """With --force, convert wrote OUT/000.png, outside OUT's layout."""
    folder = copy("paper")
    tokens = (folder / "robot_cali.txt").read_text().split()
    doc = {"board": fuzzing.SAMPLE_BOARD, "cameras": [{"name": ".."}],
           "stops": [{"hand_T_base": np.array(tokens[1 + 16 * i:17 + 16 * i], float)
                      .reshape(4, 4).tolist(), "images": {"..": f"images/camera0/{i:03d}.png"}}
                     for i in range(6)]}
    for name in ("robot_cali.txt", "calibration_object.txt", "ground_truth.json"):
        (folder / name).unlink()
    (folder / "dataset.json").write_text(json.dumps(doc))
    return folder


# -- what must now read right -----------------------------------------------------------

def _nfd(copy):
    """A camera named in NFC in ``cameras`` and in NFD in the stops: "unknown camera
    'caméra'; the cameras are ['caméra']"."""
    folder = copy("poses")

    def rename(doc):
        doc["cameras"][0]["name"] = hostile.NFC_NAME
        for stop in doc["stops"]:
            stop["camera_T_world"] = {hostile.decomposed(hostile.NFC_NAME):
                                      stop["camera_T_world"]["camera0"]}
    _edit(folder / "dataset.json", rename)
    return folder


def _agreeing_poses(copy):
    folder = copy("poses")

    def both(doc):
        stop = doc["stops"][2]
        stop["base_T_hand"] = np.linalg.inv(np.array(stop["hand_T_base"])).tolist()
    _edit(folder / "dataset.json", both)
    return folder


def _unknown_truth(copy):
    """``"hand_T_board": null``, as a real four-camera set ships: the calibration was
    refused."""
    folder = copy("poses")
    _edit(folder / "ground_truth.json", lambda d: d.update(hand_T_board=None))
    return folder


READ = {"nfd-name": _nfd, "agreeing-poses": _agreeing_poses, "unknown-truth": _unknown_truth,
        "yaml-exponent": lambda copy: _visp_value(copy("visp"), "1e-05")}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Every case of this module, run once: {case: (exit code, stderr, stdout, out)}."""
    base = tmp_path_factory.mktemp("strict")
    seeds = {"poses": fuzzing.pose_only(base / "seeds" / "poses"),
             "paper": fuzzing.paper_subset(base / "seeds" / "paper", n_stops=6)}
    seeds.update(fuzzing.foreign_seeds(base / "seeds" / "foreign", names=("visp", "csv")))

    def copier(case):
        def copy(seed):
            return Path(shutil.copytree(seeds[seed], base / case))
        return copy

    cases, outs = {}, {}
    for name, (make, _) in REFUSED.items():
        folder = make(copier(name))
        if name == "camera-named-dots":
            out = base / "converted" / "out"
            out.mkdir(parents=True)
            (out / "keep.txt").write_text("keep")
            cases[name] = ["convert", folder, out, "--force"]
        else:
            cases[name] = ["calibrate", folder, "--method", "c2", "-q"]
    for name, make in READ.items():
        outs[name] = base / f"{name}.json"
        cases[name] = ["calibrate", make(copier(name)), "--method", "c2", "-o", outs[name]]
    cases.update(_dataset_folder_cases(base, seeds["poses"]))
    cases["empty-o"] = ["calibrate", seeds["poses"], "-o", "", "-q"]
    cases["empty-rerun"] = ["calibrate", seeds["poses"], "--rerun", "", "-q"]
    cases["empty-dataset"] = ["calibrate", "", "-q"]
    done = hostile.rwhe_batch(cases)
    return {name: (*done[name], outs.get(name), base) for name in cases}


def _dataset_folder_cases(base: Path, seed: Path) -> dict:
    fleet = base / "fleet"
    for name in ("a", "b"):
        shutil.copytree(seed, fleet / name)
    return {"many-into-a-dataset": ["calibrate-many", fleet, "--output-dir", fleet / "a", "-q",
                                    "--jobs", 1],
            "compare-into-a-dataset": ["compare", fleet / "a", "--output-dir", fleet / "b",
                                       "--methods", "c2", "-q"],
            "experiment-into-a-dataset": ["experiment", "shah", "--output-dir", fleet / "b",
                                          "--trials", 1, "--n-eta", 1, "--workers", 1, "-q"]}


@pytest.mark.parametrize("case", sorted(REFUSED))
def test_refused_at_parse_time_with_the_file_and_field(runs, case):
    """Each was taken silently, or ended in an internal error (or in "information matrix
    is singular") without naming the file."""
    code, err, _, _, base = runs[case]
    line = error_line(code, err, *REFUSED[case][1])
    assert "singular" not in line, line
    if case == "camera-named-dots":  # nothing written outside OUT, nor in it
        assert sorted(p.name for p in (base / "converted").rglob("*")) == ["keep.txt", "out"]


@pytest.mark.parametrize("case", sorted(READ))
def test_read_right(runs, case):
    code, err, stdout, out, _ = runs[case]
    assert code == 0 and not err.strip(), err
    doc = json.loads(out.read_text())
    if case == "nfd-name":  # one camera, named in NFC
        assert doc["cameras"] == [hostile.NFC_NAME]
    if case == "unknown-truth":  # compared where known, the unknown entry noted
        assert "vs ground truth: X" in stdout and "hand_T_board is null (unknown)" in stdout
        assert any("hand_T_board is null" in w for w in doc["warnings"])


@pytest.mark.parametrize("case", ["many-into-a-dataset", "compare-into-a-dataset",
                                  "experiment-into-a-dataset"])
def test_outputs_never_go_into_a_dataset_folder(runs, case):
    """calibrate-many --output-dir FLEET/a (a, one of the datasets) exited 0, wrote
    a/summary.* and a/b/result.json and left a out; compare and experiment took a dataset
    folder as theirs."""
    code, err, _, _, base = runs[case]
    error_line(code, err, "--output-dir", "holds a dataset")
    for name in ("a", "b"):
        assert sorted(p.name for p in (base / "fleet" / name).iterdir()) == \
            ["dataset.json", "ground_truth.json"]


@pytest.mark.parametrize("case, needle", [("empty-o", "-o/--output"), ("empty-rerun", "--rerun"),
                                          ("empty-dataset", "dataset")])
def test_an_empty_name_is_refused(runs, case, needle):
    """``-o ''`` exited 0 and wrote nothing (and ``''`` as the dataset read the current
    folder)."""
    error_line(*runs[case][:2], needle, "empty")
