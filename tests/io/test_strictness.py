"""Issue 20's lenient or misleading readings (items 4, 6 and 7), through the CLI in a
process of its own (rwhe_graph.app.cli.main per case, the libraries loaded once):
a lone surrogate or identical views that ended in an internal error; outputs written
into a dataset folder; duplicate keys, contradicting poses, booleans in numbers,
free-text units, NUL bytes, YAML 1.1 number forms, names in two Unicode forms, an
empty -o, a ground truth with an unknown entry.  Each is one ``rwhe: error:`` line that
names the file and the field, or, where the input is fine, a run that reads it right."""

import json
import shutil
from pathlib import Path

import fuzzing
import hostile
import numpy as np
import pytest
from conftest import error_line


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    base = tmp_path_factory.mktemp("strict-seeds")
    out = {"poses": fuzzing.pose_only(base / "poses"), "paper": fuzzing.paper_subset(
        base / "paper", n_stops=6)}
    out.update(fuzzing.foreign_seeds(base / "foreign", names=("visp", "csv")))
    return out


@pytest.fixture
def copy(seeds, tmp_path):
    def make(name, as_name=None):
        return Path(shutil.copytree(seeds[name], tmp_path / (as_name or name)))
    return make


def _edit(path: Path, change):
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def _visp_value(folder: Path, token: str) -> Path:
    """ViSP's pose file of stop 2 with its first value written as ``token``."""
    path = folder / "pose_rPe_2.yaml"
    lines = path.read_text().splitlines()
    lines[3] = f"  - [{token}]"
    path.write_text("\n".join(lines) + "\n")
    return folder


def test_parse_time_refusals_each_name_the_file_and_field(copy, tmp_path):
    """Each was taken silently, or ended in an internal error or in "information matrix is
    singular" without naming the file."""
    cases = {}

    def case(name, folder, *needles):
        cases[name] = (["calibrate", folder, "--method", "c2", "-q"], needles)

    # item 4: a lone surrogate anywhere
    folder = copy("poses", "surrogate-units")
    text = (folder / "dataset.json").read_text().replace('"units": "mm"', '"units": "\\ud800"')
    (folder / "dataset.json").write_text(text)
    case("surrogate-units", folder, "dataset.json", "units", "lone surrogate")
    folder = copy("poses", "surrogate-name")
    text = (folder / "dataset.json").read_text().replace('"camera0"', '"cam\\udfffera"')
    (folder / "dataset.json").write_text(text)
    case("surrogate-name", folder, "dataset.json", "cameras[0].name", "lone surrogate")
    folder = copy("visp", "surrogate-yaml")
    (folder / "pose_rPe_2.yaml").write_text((folder / "pose_rPe_2.yaml").read_text()
                                            + 'note: "\\ud800"\n')
    case("surrogate-yaml", folder, "pose_rPe_2.yaml", "line 10")  # libyaml refuses it
    # item 7: duplicate keys
    folder = copy("poses", "duplicate-json")
    text = (folder / "dataset.json").read_text()
    (folder / "dataset.json").write_text(text.replace(
        '"hand_T_base"', '"hand_T_base": [[1, 0, 0, 5], [0, 1, 0, 0], [0, 0, 1, 0],'
        ' [0, 0, 0, 1]], "hand_T_base"', 1))
    case("duplicate-json", folder, "dataset.json", "'hand_T_base' appears twice")
    folder = copy("visp", "duplicate-yaml")
    (folder / "pose_rPe_2.yaml").write_text((folder / "pose_rPe_2.yaml").read_text()
                                            + "rows: 6\n")
    case("duplicate-yaml", folder, "pose_rPe_2.yaml", "'rows' appears twice", "line")
    # contradicting pose entries
    folder = copy("poses", "two-poses")

    def both(doc):
        stop = doc["stops"][2]
        stop["base_T_hand"] = np.linalg.inv(np.array(stop["hand_T_base"])).tolist()
        stop["base_T_hand"][1][3] += 3.0
    _edit(folder / "dataset.json", both)
    case("two-poses", folder, "stops[2]", "hand_T_base and base_T_hand give different")
    # booleans in numbers
    folder = copy("poses", "boolean")
    _edit(folder / "dataset.json", lambda d: d["stops"][1]["hand_T_base"][3].__setitem__(3, True))
    case("boolean", folder, "stops[1].hand_T_base", "boolean")
    # free-text units
    folder = copy("poses", "furlongs")
    _edit(folder / "dataset.json", lambda d: d.update(units="furlongs"))
    case("furlongs", folder, "dataset.json", "units", "'furlongs'", "m, cm, mm, in")
    # a NUL byte
    folder = copy("csv", "nul")
    lines = (folder / "poses.csv").read_text().splitlines()
    lines[3] = lines[3].replace(",", ",\x00", 1)
    (folder / "poses.csv").write_text("\n".join(lines) + "\n")
    case("nul", folder, "poses.csv", "NUL", "line 4")
    # YAML 1.1 number forms (1_0 was read as 10 m; 0x10 and 1:30 ended in "information
    # matrix is singular")
    for token in ("1_0", "0x10", "1:30", "0o17", "017"):
        folder = _visp_value(copy("visp", f"yaml-{token.replace(':', '-')}"), token)
        case(f"yaml {token}", folder, "pose_rPe_2.yaml", "data[0]", token)
    # item 4: identical images of a camera; board poses that do not change
    folder = copy("paper", "identical")
    for image in sorted((folder / "images" / "camera0").iterdir())[1:]:
        shutil.copy(folder / "images" / "camera0" / "000.png", image)
    case("identical", folder, "camera0", "same pixels", "copies of one image")
    folder = copy("poses", "same-board-pose")
    _edit(folder / "dataset.json", lambda d: [s.update(camera_T_world=d["stops"][0][
        "camera_T_world"]) for s in d["stops"]])
    case("same-board-pose", folder, "board poses do not change")
    done = hostile.rwhe_batch({name: args for name, (args, _) in cases.items()})
    for name, (_, needles) in cases.items():
        code, err, _ = done[name]
        line = error_line(code, err, *needles)
        assert "internal error" not in line and "singular" not in line, (name, line)


def test_what_reads_right_now(copy, tmp_path):
    """Inputs that were misread: a camera name in two Unicode forms ("unknown camera
    'caméra'; the cameras are ['caméra']"); agreeing hand_T_base and base_T_hand; a ground
    truth with an unknown entry (the whole calibration was refused); YAML's 1e-05."""
    nfd = copy("poses", "nfd")
    nfc_name, nfd_name = hostile.NFC_NAME, hostile.decomposed(hostile.NFC_NAME)
    assert nfc_name != nfd_name

    def rename(doc):
        doc["cameras"][0]["name"] = nfc_name
        for stop in doc["stops"]:
            stop["camera_T_world"] = {nfd_name: stop["camera_T_world"]["camera0"]}
    _edit(nfd / "dataset.json", rename)
    agree = copy("poses", "agree")

    def both(doc):
        stop = doc["stops"][2]
        stop["base_T_hand"] = np.linalg.inv(np.array(stop["hand_T_base"])).tolist()
    _edit(agree / "dataset.json", both)
    truth = copy("poses", "truth")
    _edit(truth / "ground_truth.json", lambda d: d.update(hand_T_board=None))
    exponent = _visp_value(copy("visp", "exponent"), "1e-05")
    runs = {name: ["calibrate", folder, "--method", "c2", "-o", tmp_path / f"{name}.json"]
            for name, folder in (("nfd", nfd), ("agree", agree), ("truth", truth),
                                 ("exponent", exponent))}
    done = hostile.rwhe_batch(runs)
    for name, (code, err, _) in done.items():
        assert code == 0 and not err.strip(), (name, err)
    assert json.loads((tmp_path / "nfd.json").read_text())["cameras"] == [nfc_name]
    summary = done["truth"][2]
    assert "vs ground truth: X" in summary and "hand_T_board is null (unknown)" in summary
    assert any("hand_T_board is null" in w for w in
               json.loads((tmp_path / "truth.json").read_text())["warnings"])


def test_outputs_never_go_into_a_dataset_folder(copy, tmp_path):
    """calibrate-many --output-dir FLEET/a (a one of the datasets) exited 0, wrote
    a/summary.* and a/b/result.json and left a out; compare and experiment took a dataset
    folder as theirs; convert with a camera named '..' and --force wrote OUT/000.png."""
    fleet = tmp_path / "fleet"
    for name in ("a", "b"):
        shutil.copytree(copy("poses", f"seed-{name}"), fleet / name)
    before = {p: p.read_bytes() for p in fleet.rglob("*") if p.is_file()}
    dots = copy("paper", "dots")
    tokens = (dots / "robot_cali.txt").read_text().split()
    doc = {"board": fuzzing.SAMPLE_BOARD, "cameras": [{"name": ".."}],
           "stops": [{"hand_T_base": np.array(tokens[1 + 16 * i:17 + 16 * i], float)
                      .reshape(4, 4).tolist(), "images": {"..": f"images/camera0/{i:03d}.png"}}
                     for i in range(6)]}
    for name in ("robot_cali.txt", "calibration_object.txt", "ground_truth.json"):
        (dots / name).unlink()
    (dots / "dataset.json").write_text(json.dumps(doc))
    out = tmp_path / "converted" / "out"
    out.mkdir(parents=True)
    (out / "keep.txt").write_text("keep")
    runs = {"many": ["calibrate-many", fleet, "--output-dir", fleet / "a", "-q", "--jobs", 1],
            "compare": ["compare", fleet / "a", "--output-dir", fleet / "b", "--methods", "c2",
                        "-q"],
            "experiment": ["experiment", "shah", "--output-dir", fleet / "b", "--trials", 1,
                           "--n-eta", 1, "--workers", 1, "-q"],
            "convert": ["convert", dots, out, "--force"]}
    done = hostile.rwhe_batch(runs)
    for name in ("many", "compare", "experiment"):
        error_line(*done[name][:2], "--output-dir", "holds a dataset")
    error_line(*done["convert"][:2], "dataset.json", "cameras[0].name", "'..'")
    assert {p: p.read_bytes() for p in fleet.rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in (tmp_path / "converted").rglob("*")) == ["keep.txt", "out"]


def test_an_empty_output_name_is_refused(copy, tmp_path):
    """``-o ''`` exited 0 and wrote nothing."""
    folder = copy("poses")
    done = hostile.rwhe_batch({"o": ["calibrate", folder, "-o", "", "-q"],
                               "rerun": ["calibrate", folder, "--rerun", "", "-q"],
                               "dataset": ["calibrate", "", "-q"]})
    error_line(*done["o"][:2], "-o/--output", "empty")
    error_line(*done["rerun"][:2], "--rerun", "empty")
    error_line(*done["dataset"][:2], "dataset", "empty")
