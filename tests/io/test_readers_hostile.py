"""Issue 11's standard for issue 10's readers (ViSP, RWHE-Calib, easy_handeye, CSV, ROS 1
and ROS 2 bags): each defect class in each layout is one clear CalibrationError, and
through the CLI one ``rwhe: error:`` line, exit 2, nothing written.

Defect classes: non-UTF-8 bytes, a FIFO, a symlink out of the folder, an oversize file,
NaN / inf / 1e308 numbers, wrong types, deep nesting and YAML alias bombs, a truncated
bag; plus ``--output`` onto a file a layout reads, and ``rwhe check`` / ``rwhe convert``
on every layout."""

import json
import os
import shutil
import time
from pathlib import Path

import fuzzing
import pytest
from conftest import error_line, run_cli

from rwhe_graph.errors import CalibrationError
from rwhe_graph.io.readers import load_dataset
from rwhe_graph.model import limits

LAYOUTS = list(fuzzing.FOREIGN)
#: Each layout's main file (the robot poses), relative to its folder.
MAIN = {"visp": "pose_rPe_2.yaml", "rwhe_calib": "RobotPosesVec.txt",
        "easy_handeye": "rwhe.samples", "csv": "poses.csv", "rosbag1": "calib.bag",
        "rosbag2": "metadata.yaml"}
#: The text files of each layout that a reader decodes (rwhe.json in every one).
TEXT = {"visp": ["pose_rPe_2.yaml", "pose_cPo_3.yaml", "camera.xml", "rwhe.json"],
        "rwhe_calib": ["RobotPosesVec.txt", "rwhe.json"],
        "easy_handeye": ["rwhe.samples", "rwhe.json"],
        "csv": ["poses.csv", "rwhe.json"], "rosbag1": ["rwhe.json"],
        "rosbag2": ["metadata.yaml", "rwhe.json"]}
#: Each main file's size bound.
BOUND = {"visp": limits.MAX_YAML_BYTES, "rwhe_calib": limits.MAX_TEXT_BYTES,
         "easy_handeye": limits.MAX_YAML_BYTES, "csv": limits.MAX_TEXT_BYTES,
         "rosbag1": limits.MAX_BAG_BYTES, "rosbag2": limits.MAX_YAML_BYTES}


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    pytest.importorskip("rosbags")
    return fuzzing.foreign_seeds(tmp_path_factory.mktemp("foreign"))


@pytest.fixture
def copy(seeds, tmp_path):
    """copy(layout) -> a fresh copy of the layout's sample (with outside.txt beside it)."""
    (tmp_path / "outside.txt").write_text("a text file outside the dataset folder\n")

    def make(layout):
        return Path(shutil.copytree(seeds[layout], tmp_path / layout, symlinks=True))
    return make


def refused(folder, *needles, seconds=10.0, **settings) -> str:
    """load_dataset raises one CalibrationError (one line, naming each needle) in time."""
    start = time.perf_counter()
    with fuzzing.time_limit(seconds), pytest.raises(CalibrationError) as info:
        load_dataset(folder, **settings)
    message = str(info.value)
    assert time.perf_counter() - start < seconds
    assert message.strip() and "\n" not in message, message
    for needle in needles:
        assert needle in message, message
    return message


cli = run_cli


def _yaml_edit(path: Path, change):
    """The YAML file changed in place by ``change(doc)``, or replaced by what it returns."""
    import yaml

    doc = yaml.safe_load(path.read_text())
    doc = change(doc) or doc
    path.write_text(yaml.safe_dump(doc))


def _bag(copy, layout, edit):
    """The layout's sample with its bag written again through ``edit(types, messages)``."""
    folder = copy(layout)
    paper = load_dataset(fuzzing.paper_subset(folder.parent / "paper-src"))
    ros1 = layout == "rosbag1"
    if ros1:
        (folder / "calib.bag").unlink()
        fuzzing.write_bag(folder / "calib.bag", paper, True, edit=edit)
    else:
        settings = (folder / "rwhe.json").read_text()
        shutil.rmtree(folder)
        fuzzing.write_bag(folder, paper, False, edit=edit)
        (folder / "rwhe.json").write_text(settings)
    return folder


def _first_tf(types, messages, **values):
    """The messages with the first /tf sample's translation fields set to ``values``."""
    out, done = [], False
    for topic, msgtype, stamp, msg in messages:
        changed = msg
        if topic == "/tf" and not done:
            tr = msg.transforms[0]
            t = tr.transform.translation
            vec = types["geometry_msgs/msg/Vector3"](**{"x": t.x, "y": t.y, "z": t.z, **values})
            tr = types["geometry_msgs/msg/TransformStamped"](
                header=tr.header, child_frame_id=tr.child_frame_id,
                transform=types["geometry_msgs/msg/Transform"](translation=vec,
                                                               rotation=tr.transform.rotation))
            changed = types["tf2_msgs/msg/TFMessage"](transforms=[tr])
            done = True
        out.append((topic, msgtype, stamp, changed))
    return out


def _images(**fields):
    """An edit that replaces fields of every image message (``data`` may be a function of
    the original data)."""
    def edit(types, messages):
        out = []
        for topic, msgtype, stamp, msg in messages:
            if topic == "/cam/image":
                given = {k: getattr(msg, k) for k in ("header", "height", "width", "encoding",
                                                      "is_bigendian", "step", "data")}
                given.update({k: v(given[k]) if callable(v) else v for k, v in fields.items()})
                msg = types["sensor_msgs/msg/Image"](**given)  # noqa: PLW2901
            out.append((topic, msgtype, stamp, msg))
        return out
    return edit


# -- the samples load, and only their own reader takes them ---------------------------

@pytest.mark.parametrize("layout", LAYOUTS)
def test_the_samples_load(seeds, layout):
    problem = load_dataset(seeds[layout])
    assert len(problem.stops) >= 4


# -- non-UTF-8 bytes -----------------------------------------------------------------

@pytest.mark.parametrize("layout,name", [(lay, name) for lay in LAYOUTS for name in TEXT[lay]])
def test_non_utf8_bytes(copy, layout, name):
    folder = copy(layout)
    path = folder / name
    lines = path.read_bytes().count(b"\n")
    path.write_bytes(path.read_bytes() + b"# caf\xe9 \xff\n")
    refused(folder, name, "not UTF-8", f"line {lines + 1}", "save the file as UTF-8")


# -- FIFOs, symlinks out of the folder, oversize files --------------------------------

@pytest.mark.parametrize("layout", LAYOUTS + ["rosbag2-storage", "visp-image", "csv-image"])
def test_a_fifo_is_refused_without_opening_it(copy, layout):
    layout, _, which = layout.partition("-")
    folder = copy(layout)
    name = {"storage": "bag.db3", "image": "image-1.png" if layout == "visp" else
            "images/camera0/001.png"}.get(which, MAIN[layout])
    (folder / name).unlink()
    os.mkfifo(folder / name)
    refused(folder, Path(name).name, "FIFO", seconds=5.0)


@pytest.mark.parametrize("layout,name", [(lay, MAIN[lay]) for lay in LAYOUTS]
                         + [("visp", "camera.xml"), ("csv", "rwhe.json"),
                            ("rosbag2", "bag.db3"), ("rwhe_calib", "im_02.png")])
def test_a_symlink_out_of_the_folder_is_refused(copy, tmp_path, layout, name):
    folder = copy(layout)
    outside = tmp_path / ("outside" + Path(name).suffix)
    shutil.move(folder / name, outside)
    (folder / name).symlink_to(outside)
    refused(folder, "outside the dataset folder", "--allow-outside")
    load_dataset(folder, allow_outside=True)  # for those who mean it


def test_a_camera_folder_symlinked_out_is_refused(copy, tmp_path):
    folder = copy("csv")
    shutil.move(folder / "images" / "camera0", tmp_path / "elsewhere")
    (folder / "images" / "camera0").symlink_to(tmp_path / "elsewhere")
    refused(folder, "outside the dataset folder")


@pytest.mark.parametrize("layout,name", [(lay, MAIN[lay]) for lay in LAYOUTS]
                         + [("visp", "camera.xml"), ("csv", "rwhe.json")])
def test_an_oversize_file_is_refused_before_it_is_read(copy, layout, name):
    folder = copy(layout)
    bound = {"camera.xml": limits.MAX_XML_BYTES, "rwhe.json": limits.MAX_SETTINGS_BYTES}.get(
        name, BOUND[layout])
    os.truncate(folder / name, bound + 1)  # sparse: nothing is allocated or read
    refused(folder, name, f"{bound + 1} bytes", f"at most {bound}", seconds=5.0)


# -- numbers: NaN, infinity, 1e308 ---------------------------------------------------

NASTY = [("nan", "NaN"), ("inf", "NaN"), ("1e308", "out of range")]


@pytest.mark.parametrize("token,needle", NASTY)
def test_visp_pose_numbers(copy, token, needle):
    folder = copy("visp")
    yaml_token = {"nan": ".nan", "inf": ".inf", "1e308": "1.0e+308"}[token]
    text = (folder / "pose_rPe_2.yaml").read_text().splitlines()
    text[3] = f"  - [{yaml_token}]"
    (folder / "pose_rPe_2.yaml").write_text("\n".join(text) + "\n")
    refused(folder, "pose_rPe_2.yaml", needle)


@pytest.mark.parametrize("token,needle", NASTY)
def test_visp_camera_xml_numbers(copy, token, needle):
    folder = copy("visp")
    xml = (folder / "camera.xml").read_text()
    start, end = xml.index("<px>") + 4, xml.index("</px>")
    (folder / "camera.xml").write_text(xml[:start] + token + xml[end:])
    refused(folder, "camera.xml", "<px>", needle if token != "1e308" else "out of range")


@pytest.mark.parametrize("token,needle", NASTY)
@pytest.mark.parametrize("layout", ["rwhe_calib", "csv"])
def test_text_pose_numbers(copy, layout, token, needle):
    folder = copy(layout)
    path = folder / MAIN[layout]
    lines = path.read_text().splitlines()
    row = 2 if layout == "csv" else 0           # the first pose
    sep = "," if layout == "csv" else " "
    fields = lines[row].split(sep)
    fields[{"csv": 0, "rwhe_calib": 3}[layout]] = token   # x (a translation)
    lines[row] = sep.join(fields)
    path.write_text("\n".join(lines) + "\n")
    refused(folder, MAIN[layout], f"line {row + 1}", needle)


@pytest.mark.parametrize("token,needle", NASTY)
def test_easy_handeye_numbers(copy, token, needle):
    folder = copy("easy_handeye")
    value = float(token)
    _yaml_edit(folder / "rwhe.samples",
               lambda d: d["samples"][1]["robot"]["translation"].update(x=value))
    refused(folder, "rwhe.samples", "samples[1].robot.translation.x" if token != "1e308"
            else "samples[1].robot", needle)


@pytest.mark.parametrize("layout", ["rosbag1", "rosbag2"])
@pytest.mark.parametrize("value,needle", [(float("nan"), "NaN"), (float("inf"), "NaN"),
                                          (1e308, "out of range")])
def test_bag_tf_numbers(copy, layout, value, needle):
    folder = _bag(copy, layout, lambda types, msgs: _first_tf(types, msgs, x=value))
    refused(folder, "tf link1 -> tool0", needle)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("key,value,needle", [
    ("board", {"type": "chessboard", "rows": 6, "cols": 8, "square": 1e308}, "out of range"),
    ("board", {"type": "chessboard", "rows": float("nan"), "cols": 8, "square": 25},
     "rows"),
    ("tolerance", float("nan"), "NaN"), ("tolerance", 1e308, "out of range")])
def test_settings_numbers(copy, layout, key, value, needle):
    refused(_with_setting(copy(layout), key, value), "rwhe.json", key, needle)


def _with_setting(folder, key, value):
    """The folder with ``key`` of its rwhe.json set to ``value``."""
    doc = json.loads((folder / "rwhe.json").read_text())
    doc[key] = value
    (folder / "rwhe.json").write_text(json.dumps(doc))
    return folder


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -1.0, 1e308])
def test_a_tolerance_flag_is_checked_like_the_file(seeds, value):
    refused(seeds["rosbag1"], "--tolerance", tolerance=value)


# -- wrong types ----------------------------------------------------------------------

@pytest.mark.parametrize("change,needle", [
    (lambda d: d.update(data="abc"), "data: expected a list"),
    (lambda d: d["data"].__setitem__(2, ["abc"]), "data[2]: expected a number, got the string"),
    (lambda d: d["data"].__setitem__(2, [True]), "data[2]: expected a number, got true"),
    (lambda d: d["data"].pop() and None, "data: expected 6..6"),
    (lambda d: d.update(rows=[6]), "rows"),
    (lambda d: [d], "expected an object"),
    (lambda d: d.pop("data") and None, "missing 'data'")])
def test_visp_wrong_types(copy, change, needle):
    folder = copy("visp")
    _yaml_edit(folder / "pose_rPe_2.yaml", change)
    refused(folder, "pose_rPe_2.yaml", needle)


@pytest.mark.parametrize("xml,needle", [
    ("<root><camera><image_width>abc</image_width></camera></root>", "<image_width>"),
    ("<root><camera/></root>", "<image_width> missing"),
    ("<root><cam/></root>", "no <camera>"),
    ("<root><camera>", "not XML"),
    ('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;">]>'
     "<root>&b;</root>", "DTD")])
def test_visp_camera_xml_wrong_structure(copy, xml, needle):
    folder = copy("visp")
    (folder / "camera.xml").write_text(xml)
    refused(folder, "camera.xml", needle)


def test_visp_two_files_for_one_stop_and_two_prefixes(copy):
    folder = copy("visp")
    shutil.copy(folder / "pose_rPe_2.yaml", folder / "pose_rPe_02.yaml")
    refused(folder, "both the pose of stop 2")
    (folder / "pose_rPe_02.yaml").rename(folder / "other_pose_rPe_7.yaml")
    refused(folder, "2 prefixes")


@pytest.mark.parametrize("change,needle", [
    (lambda d: d["samples"][0].update(robot=[1, 2, 3]), "samples[0].robot: expected an object"),
    (lambda d: d["samples"][0]["robot"]["translation"].update(x="abc"),
     "samples[0].robot.translation.x: expected a number, got the string"),
    (lambda d: d["samples"][0]["robot"].pop("rotation") and None,
     "samples[0].robot: missing 'rotation'"),
    (lambda d: d["samples"][0]["optical"]["rotation"].update(w=0.0),
     "samples[0].optical: quaternion norm"),
    (lambda d: d["parameters"].update(eye_on_hand="yes"), "eye_on_hand: expected true or"),
    (lambda d: d.update(samples={"a": 1}), "samples: expected a list"),
    (lambda d: d.update(samples=[]), "samples: expected 1.."),
    (lambda d: d["samples"].__setitem__(1, 5), "samples[1]: expected an object")])
def test_easy_handeye_wrong_types(copy, change, needle):
    folder = copy("easy_handeye")
    _yaml_edit(folder / "rwhe.samples", change)
    refused(folder, "rwhe.samples", needle)


@pytest.mark.parametrize("layout", ["csv", "rwhe_calib"])
@pytest.mark.parametrize("row,needle", [("abc def", "not numbers"), ("1 2 3", "3 numbers"),
                                        ("0x10 " * 16, "not numbers")])
def test_text_layouts_wrong_rows(copy, layout, row, needle):
    folder = copy(layout)
    path = folder / MAIN[layout]
    path.write_text(path.read_text() + row + "\n")
    refused(folder, MAIN[layout], f"line {len(path.read_text().splitlines())}", needle)


def test_csv_first_row_that_is_no_header_is_not_skipped(copy):
    """A damaged first pose was taken for a header row of names: a stop went missing."""
    folder = copy("csv")
    lines = (folder / "poses.csv").read_text().splitlines()
    lines[2] = lines[2].replace(",", ",abc,", 1)
    (folder / "poses.csv").write_text("\n".join(lines) + "\n")
    refused(folder, "poses.csv", "line 3", "not numbers")


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("key,value,needle", [
    ("board", [1, 2], "expected an object"), ("mount", 5, "expected a string"),
    ("mount", "eye-on-head", "is not one of"), ("image_topic", 5, "expected a list"),
    ("image_topic", ["/a", "/a"], "repeats"), ("tolerance", "abc", "expected a tolerance"),
    ("base_frame", ["base"], "expected a string"), ("units", "m", "mm"),
    ("moutn", "eye-to-hand", "unknown setting"), ("stops", 3, "expected a string")])
def test_settings_wrong_types(copy, layout, key, value, needle):
    refused(_with_setting(copy(layout), key, value), "rwhe.json", key, needle)


@pytest.mark.parametrize("document,needle", [("[1, 2]", "expected an object"),
                                             ("{", "invalid JSON")])
def test_settings_document(copy, document, needle):
    folder = copy("csv")
    (folder / "rwhe.json").write_text(document)
    refused(folder, "rwhe.json", needle)


def test_bag_image_topic_of_another_type(seeds):
    refused(seeds["rosbag1"], "'/tf'", "not an image", image_topic="/tf")


def test_bag_image_message_with_too_few_bytes(copy):
    folder = _bag(copy, "rosbag1", _images(data=lambda data: data[:100]))
    refused(folder, "/cam/image", "100 bytes of data")


@pytest.mark.parametrize("fields,needle", [
    ({"encoding": "bayer_rggb8"}, "not supported"), ({"height": 1}, "image is 512x1 pixels"),
    ({"width": 100_000, "height": 100_000}, "at most"), ({"step": 3}, "step 3 is shorter")])
def test_bag_image_encoding_size_and_step(copy, fields, needle):
    folder = _bag(copy, "rosbag1", _images(**fields))
    refused(folder, "/cam/image", needle)


# -- deep nesting and YAML bombs -----------------------------------------------------

def _billion_laughs(levels=9) -> str:
    return fuzzing._yaml_bomb(levels)


@pytest.mark.parametrize("layout", ["visp", "easy_handeye", "rosbag2"])
@pytest.mark.parametrize("document,needle", [
    (_billion_laughs(), "aliases expanded"), ("a: &a [*a]\n", "recursive"),
    ("[" * 100 + "]" * 100, "nested more than 32 levels"),
    ("a:\n" + "".join("  " * k + "- \n" for k in range(1, 60)), "nested more than 32"),
    ("!!python/object/apply:os.system ['echo pwned']\n", "invalid YAML"),
    ("a: " + "9" * 5000 + "\n", "a value YAML cannot read"),
    ("a: 1\n---\nb: 2\n", "invalid YAML")])
def test_yaml_bombs_and_nesting_are_refused_quickly(copy, layout, document, needle):
    folder = copy(layout)
    (folder / MAIN[layout]).write_text(document)
    refused(folder, MAIN[layout], needle, seconds=2.0)


def test_benign_yaml_aliases_are_read(copy):
    """The dumper writes an anchor and aliases for one object used twice: that is fine."""
    folder = copy("easy_handeye")
    _yaml_edit(folder / "rwhe.samples", lambda d: d.update(samples=[d["samples"][0]] * 4))
    assert "*id" in (folder / "rwhe.samples").read_text()
    assert len(load_dataset(folder).stops) == 4


@pytest.mark.parametrize("layout", LAYOUTS)
def test_deep_json_in_the_settings(copy, layout):
    folder = copy(layout)
    doc = json.loads((folder / "rwhe.json").read_text())
    (folder / "rwhe.json").write_text(json.dumps(doc)[:-1] + ', "_deep": '
                                      + "[" * 100_000 + "]" * 100_000 + "}")
    refused(folder, "rwhe.json", "nested more than", seconds=5.0)


# -- truncated and damaged bags ------------------------------------------------------

@pytest.mark.parametrize("layout,name", [("rosbag1", "calib.bag"), ("rosbag2", "bag.db3")])
@pytest.mark.parametrize("keep", [0.5, 0.9, 100])
def test_a_truncated_bag(copy, layout, name, keep):
    folder = copy(layout)
    path = folder / name
    size = path.stat().st_size
    os.truncate(path, int(size * keep) if keep < 1 else keep)
    refused(folder, "cannot read the bag")


def test_a_bag_with_damaged_bytes_names_the_topic(copy):
    folder = copy("rosbag1")
    data = bytearray((folder / "calib.bag").read_bytes())
    at = data.index(b"mono8")
    data[at - 8:at + 200] = b"\xff" * 208
    (folder / "calib.bag").write_bytes(bytes(data))
    message = refused(folder, "calib.bag")
    assert "topic /cam/image" in message or "cannot read the bag" in message


def test_ros2_metadata_naming_files_that_are_not_there(copy):
    folder = copy("rosbag2")
    text = (folder / "metadata.yaml").read_text().replace("- bag.db3", "- ../outside.txt")
    (folder / "metadata.yaml").write_text(text)
    refused(folder, "relative_file_paths[0]", "not a file name in the bag's folder")
    (folder / "metadata.yaml").write_text(text.replace("../outside.txt", "missing.db3"))
    refused(folder, "relative_file_paths[0]", "no such file")


# -- the CLI: one line, exit 2, nothing written ----------------------------------------

@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("damage", ["utf8", "fifo", "bomb"])
def test_cli_one_error_line_and_nothing_written(copy, tmp_path_factory, layout, damage):
    folder = copy(layout)
    name = MAIN[layout] if damage != "utf8" or layout != "rosbag1" else "rwhe.json"
    path = folder / name
    if damage == "utf8":
        path.write_bytes(path.read_bytes() + b"\n\xff\n")
    elif damage == "fifo":
        path.unlink()
        os.mkfifo(path)
    else:
        (folder / "rwhe.json").write_text('{"_a": ' + "[" * 50_000 + "]" * 50_000 + "}")
    out = tmp_path_factory.mktemp("out")  # beside, not in, the folder that holds the bag
    for args in (["calibrate", folder, "-o", out / "result.json", "-q"],
                 ["convert", folder, out / "converted"]):
        with fuzzing.time_limit(30):
            code, _, err = cli(*args)
        error_line(code, err, Path(name).name if damage != "bomb" else "rwhe.json")
        assert list(out.iterdir()) == []
    code, stdout, err = cli("check", folder)
    assert code == 1 and not err.strip() and "problem" in stdout, (stdout, err)


# -- no output onto a file a layout reads ---------------------------------------------

@pytest.mark.parametrize("layout,name", [
    ("visp", "pose_rPe_2.yaml"), ("visp", "pose_cPo_3.yaml"), ("visp", "camera.xml"),
    ("visp", "image-1.png"), ("visp", "rwhe.json"), ("rwhe_calib", "RobotPosesVec.txt"),
    ("rwhe_calib", "im_01.png"), ("easy_handeye", "rwhe.samples"), ("csv", "poses.csv"),
    ("csv", "images/camera0/new.json"), ("csv", "rwhe.json"), ("rosbag1", "calib.bag"),
    ("rosbag1", "rwhe.json"), ("rosbag2", "metadata.yaml"), ("rosbag2", "bag.db3"),
    ("csv", "metadata.yaml"), ("visp", "poses.csv"), ("easy_handeye", "RobotPosesVec.txt")])
def test_output_onto_a_file_a_layout_reads_is_refused(copy, layout, name):
    """Including names of other layouts that are not there yet (an output would turn the
    folder into another layout)."""
    folder = copy(layout)
    target = folder / name
    before = target.read_bytes() if target.exists() else None
    code, _, err = cli("calibrate", folder, "--method", "c2", "-o", target, "-q")
    error_line(code, err, "writing it would change the dataset")
    assert (target.read_bytes() if target.exists() else None) == before


def test_output_onto_the_bag_given_as_the_dataset(seeds, tmp_path):
    bag = Path(shutil.copytree(seeds["rosbag1"], tmp_path / "b")) / "calib.bag"
    before = bag.read_bytes()
    code, _, err = cli("calibrate", bag, "--method", "c2", "-o", bag, "-q")
    error_line(code, err, "writing it would change the dataset")
    assert bag.read_bytes() == before


# -- rwhe check and rwhe convert on every layout --------------------------------------

@pytest.mark.parametrize("layout", LAYOUTS)
def test_convert_and_check_every_layout(seeds, tmp_path, layout):
    problem = load_dataset(seeds[layout])
    code, stdout, err = cli("convert", seeds[layout], tmp_path / "native")
    assert code == 0, err
    again = load_dataset(tmp_path / "native")
    assert len(again.stops) == len(problem.stops) and again.board == problem.board
    for folder in (seeds[layout], tmp_path / "native"):
        code, stdout, err = cli("check", folder, "--jobs", "1")
        assert code in (0, 1) and "Traceback" not in err and not err.strip(), err
        assert stdout.startswith(f"rwhe check {folder}"), stdout


# -- rotations that are not rotations ------------------------------------------------

def _matrix_rows(copy, layout):
    """The layout's sample with its poses as row-major 4x4 lines; (folder, path, rows)."""
    folder = copy(layout)
    path = folder / MAIN[layout]
    if layout == "csv":  # from x y z qx qy qz qw rows to 16 numbers, hand_T_base in mm
        rows = [s.hand_T_base.ravel().tolist() for s in load_dataset(folder).stops]
        head = ["# hand_T_base mm"]
    else:
        rows = [[float(v) for v in line.split()] for line in path.read_text().splitlines()]
        head = []
    return folder, path, head, rows


@pytest.mark.parametrize("layout", ["csv", "rwhe_calib"])
@pytest.mark.parametrize("damage,needle", [
    ("scale", "not orthonormal"), ("shear", "not orthonormal"),
    ("mirror", "determinant"), ("last-row", "last row"), ("big", "at most 1 in size")])
def test_matrix_rows_that_are_not_rigid(copy, layout, damage, needle):
    folder, path, head, rows = _matrix_rows(copy, layout)
    row = rows[1]
    if damage == "scale":
        row[:3] = [1.01 * v for v in row[:3]]
    elif damage == "shear":
        row[1] += 0.05
    elif damage == "mirror":  # a reflection: orthonormal, determinant -1
        row[0:3], row[4:7], row[8:11] = ([-v for v in row[0:3]], [-v for v in row[4:7]],
                                         [-v for v in row[8:11]])
    elif damage == "last-row":
        row[15] = 2.0
    else:
        row[0] = 3.0
    path.write_text("\n".join(head + [" ".join(map(repr, r)) for r in rows]) + "\n")
    line = len(head) + 2
    refused(folder, MAIN[layout], f"line {line}", needle)


def test_the_matrix_rows_load_undamaged(copy):
    for layout in ("csv", "rwhe_calib"):
        folder, path, head, rows = _matrix_rows(copy, layout)
        path.write_text("\n".join(head + [" ".join(map(repr, r)) for r in rows]) + "\n")
        assert len(load_dataset(folder).stops) == len(rows)


@pytest.mark.parametrize("layout", ["rosbag1", "easy_handeye", "csv"])
def test_quaternions_of_another_norm(copy, layout):
    if layout == "rosbag1":
        def edit(types, messages):
            out = []
            for topic, msgtype, stamp, msg in messages:
                if topic == "/tf":
                    tr = msg.transforms[0]
                    q = tr.transform.rotation
                    rot = types["geometry_msgs/msg/Quaternion"](x=2 * q.x, y=2 * q.y,
                                                                 z=2 * q.z, w=2 * q.w)
                    tr = types["geometry_msgs/msg/TransformStamped"](
                        header=tr.header, child_frame_id=tr.child_frame_id,
                        transform=types["geometry_msgs/msg/Transform"](
                            translation=tr.transform.translation, rotation=rot))
                    msg = types["tf2_msgs/msg/TFMessage"](transforms=[tr])  # noqa: PLW2901
                out.append((topic, msgtype, stamp, msg))
            return out
        folder = _bag(copy, layout, edit)
        needle = "tf link1 -> tool0"
    elif layout == "easy_handeye":
        folder = copy(layout)
        _yaml_edit(folder / "rwhe.samples",
                   lambda d: d["samples"][2]["robot"]["rotation"].update(w=3.0))
        needle = "samples[2].robot"
    else:
        folder = copy(layout)
        lines = (folder / "poses.csv").read_text().splitlines()
        fields = lines[3].split(",")
        fields[6] = repr(float(fields[6]) * 1.5)
        lines[3] = ",".join(fields)
        (folder / "poses.csv").write_text("\n".join(lines) + "\n")
        needle = "line 4"
    refused(folder, needle, "quaternion", "not a rotation")


# -- counts that do not match --------------------------------------------------------

@pytest.mark.parametrize("layout,change,needles", [
    ("csv", "remove-image", ("images/camera0", "3 images", "has 4 poses")),
    ("csv", "extra-image", ("images/camera0", "5 images", "has 4 poses")),
    ("csv", "second-camera-short", ("camera1", "3 images", "has 4 poses")),
    ("csv", "extra-pose", ("images/camera0", "4 images", "has 5 poses")),
    ("rwhe_calib", "remove-image", ("3 images", "RobotPosesVec.txt has 4 poses")),
    ("rwhe_calib", "extra-pose", ("4 images", "RobotPosesVec.txt has 5 poses")),
    ("visp", "orphan-image", ("image-9.png", "stop 9", "pose_rPe_9.yaml")),
    ("visp", "orphan-board-pose", ("pose_cPo_9.yaml", "stop 9", "no robot pose")),
    ("visp", "lost-robot-pose", ("pose_cPo_4.yaml", "stop 4", "no robot pose"))])
def test_counts_that_do_not_match(copy, layout, change, needles):
    folder = copy(layout)
    images = sorted((folder / "images" / "camera0").iterdir()) if layout == "csv" else \
        sorted(folder.glob("im_*.png"))
    if change == "remove-image":
        images[1].unlink()
    elif change == "extra-image":
        shutil.copy(images[0], images[0].with_name("zzz.png"))
    elif change == "second-camera-short":
        shutil.copytree(folder / "images" / "camera0", folder / "images" / "camera1")
        sorted((folder / "images" / "camera1").iterdir())[-1].unlink()
    elif change == "extra-pose":
        path = folder / MAIN[layout]
        lines = path.read_text().splitlines()
        path.write_text("\n".join(lines + [lines[-1]]) + "\n")
    elif change == "orphan-image":
        shutil.copy(folder / "image-1.png", folder / "image-9.png")
    elif change == "orphan-board-pose":
        shutil.copy(folder / "pose_cPo_3.yaml", folder / "pose_cPo_9.yaml")
    else:
        (folder / "pose_rPe_4.yaml").unlink()
    refused(folder, *needles)


# -- numbers as other programs write them --------------------------------------------

def test_visp_numbers_as_cpp_writes_them(copy):
    """ViSP writes with a C++ stream: 1e-05, which YAML 1.1 (PyYAML) reads as a string."""
    folder = copy("visp")
    before = load_dataset(folder).stops[1].hand_T_base
    lines = (folder / "pose_rPe_2.yaml").read_text().splitlines()
    assert lines[6].startswith("  - [")
    lines[6] = "  - [1e-05]"  # tux
    (folder / "pose_rPe_2.yaml").write_text("\n".join(lines) + "\n")
    after = load_dataset(folder).stops[1].hand_T_base
    assert after.shape == (4, 4) and not (after == before).all()
    for token, needle in (("1e400", "NaN and infinity"), ("inf", "NaN and infinity"),
                          ("1e5e5", "expected a number, got the string '1e5e5'"),
                          ("1.5.2", "expected a number")):
        lines[6] = f"  - [{token}]"
        (folder / "pose_rPe_2.yaml").write_text("\n".join(lines) + "\n")
        refused(folder, "pose_rPe_2.yaml", "data[3]", needle)


@pytest.mark.parametrize("token", ["1_000", "\u0661\u0662", "infinity", "0x10", "1e5e5"])
def test_text_numbers_python_would_take(copy, token):
    """float() takes 1_000 and Arabic-Indic digits; a pose file holds neither."""
    folder = copy("rwhe_calib")
    path = folder / MAIN["rwhe_calib"]
    lines = path.read_text().splitlines()
    fields = lines[2].split()
    fields[3] = token
    lines[2] = " ".join(fields)
    path.write_text("\n".join(lines) + "\n")
    refused(folder, MAIN["rwhe_calib"], "line 3")


# -- truncated text files ------------------------------------------------------------

@pytest.mark.parametrize("layout", ["visp", "rwhe_calib", "easy_handeye", "csv", "rosbag2"])
@pytest.mark.parametrize("keep", [0.0, 0.31, 0.5, 0.77, 0.97])
def test_truncated_text_files(copy, layout, keep):
    """Cut anywhere: one error naming the file (or, where the file alone says how many
    stops there are, fewer stops than before - easy_handeye's samples)."""
    folder = copy(layout)
    path = folder / MAIN[layout]
    stops = len(load_dataset(folder).stops)
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * keep)])
    start = time.perf_counter()
    try:
        with fuzzing.time_limit(10):
            problem = load_dataset(folder)
    except CalibrationError as exc:
        message = str(exc)
        assert "\n" not in message and (MAIN[layout] in message or
                                        "has 4 poses" in message), message
    else:
        assert layout == "easy_handeye" and 0 < len(problem.stops) < stops
    assert time.perf_counter() - start < 10


# -- file names that are not UTF-8 ---------------------------------------------------

def _rename(path: Path, new: bytes):
    os.rename(path, os.path.join(os.fsencode(path.parent), new))


NAME_CASES = ["csv-camera", "csv-image", "rwhe_calib-image", "visp-prefix", "visp-xml"]

#: Runs ``rwhe calibrate`` on each folder in this one process (imports once): prints
#: {case: [exit code, stderr]} as JSON.  C-level output would reach the real stderr.
_CHILD = """
import contextlib, io, json, os, sys
from rwhe_graph.app.cli import main
done = {}
for case, folder, out in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(["calibrate", os.fsdecode(os.fsencode(folder)), "--method", "c2",
                         "-q", "-o", out])
        except SystemExit as exc:
            code = exc.code
    done[case] = [code, err.getvalue()]
print(json.dumps(done))
"""


def test_names_that_are_not_utf8_through_the_cli(copy, tmp_path):
    """OpenCV's imread segfaults on a str with a lone surrogate: in a real process,
    calibrate ends with exit 0 (the names kept as the OS gave them), no signal, nothing
    on the process's own stderr."""
    import subprocess
    import sys

    runs = []
    for case in NAME_CASES:
        layout = case.partition("-")[0]
        folder = copy(layout).rename(tmp_path / case)
        if case == "csv-camera":
            _rename(folder / "images" / "camera0", b"camera\xff0")
        elif case == "csv-image":
            _rename(folder / "images" / "camera0" / "002.png", b"002\xfe.png")
        elif case == "rwhe_calib-image":
            _rename(folder / "im_02.png", b"im_02\xe9.png")
        elif case == "visp-prefix":
            for p in list(folder.iterdir()):
                if p.name.startswith(("pose_", "image-")):
                    _rename(p, b"\xff" + os.fsencode(p.name))
        else:
            _rename(folder / "camera.xml", b"camera\xff.xml")
        out = tmp_path / f"out-{case}" / "result.json"
        out.parent.mkdir()
        runs.append((case, str(folder), str(out)))
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(runs)],
                          capture_output=True, timeout=300, env=env)
    stderr = proc.stderr.decode("utf-8", "replace")
    assert proc.returncode == 0, f"exit {proc.returncode} (a signal if < 0): {stderr[-500:]}"
    assert not stderr.strip(), stderr[-500:]
    done = json.loads(proc.stdout)
    for case, _, out in runs:
        code, err = done[case]
        assert fuzzing.check_outcome(code, err, Path(out)) is None, (case, err)
        assert code == 0, (case, err)
        assert json.loads(Path(out).read_text())["method"] == "c2"


@pytest.mark.parametrize("layout", ["csv", "rwhe_calib"])
@pytest.mark.parametrize("body,needle", [("1.5 " * 4_000_000, "characters; a pose line"),
                                         ("1.5\n" * 4_000_000, "at most 100000 poses")])
def test_text_layouts_of_huge_lines_are_refused_quickly(copy, layout, body, needle):
    """16 MB on one line took a quarter of a minute to split into numbers."""
    folder = copy(layout)
    head = "# base_T_hand m\n" if layout == "csv" else ""
    (folder / MAIN[layout]).write_text(head + body)
    refused(folder, MAIN[layout], needle, seconds=3.0)


@pytest.mark.parametrize("document", ["- 1\n" * 400_000, "[" + "1, " * 400_000 + "1]\n"])
def test_a_yaml_document_of_too_many_values_is_refused_quickly(copy, document):
    """Composed by PyYAML's pure-Python loader, 1,000,000 values took over a minute; the
    bound is now counted on libyaml's events, before anything is built."""
    folder = copy("easy_handeye")
    (folder / MAIN["easy_handeye"]).write_text(document)
    refused(folder, MAIN["easy_handeye"], f"more than {limits.MAX_YAML_NODES} values",
            seconds=5.0)


# -- rwhe convert never changes the dataset, never leaves half an OUT ------------------

def _tree(folder: Path) -> dict:
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None)
            for p in sorted(folder.rglob("*"))}


@pytest.mark.parametrize("layout,out,force", [
    ("csv", "images/camera1", False), ("csv", ".", True), ("csv", "images", True),
    ("csv", "images/camera0", True), ("visp", ".", True), ("rwhe_calib", ".", True)])
def test_convert_into_the_dataset_is_refused(copy, layout, out, force):
    """Into the dataset folder a native dataset.json would turn it into another layout;
    into an image folder a new camera folder or files would change the stops."""
    folder = copy(layout)
    before = _tree(folder)
    code, _, err = cli("convert", folder, folder / out, *(["--force"] if force else []))
    error_line(code, err, "OUT", "would change the dataset")
    assert _tree(folder) == before


@pytest.mark.parametrize("layout", ["visp", "rwhe_calib"])
def test_convert_into_a_new_subfolder_of_a_dataset_is_refused(copy, layout):
    """A subfolder is no file of these layouts, but it lies inside the dataset: nothing is
    written into a dataset folder (issue 20), the folder is not even made."""
    folder = copy(layout)
    before = _tree(folder)
    code, _, err = cli("convert", folder, folder / "native")
    error_line(code, err, "holds a dataset", "would change the dataset")
    assert _tree(folder) == before and not (folder / "native").exists()


def test_convert_that_fails_midway_leaves_no_half_written_out(copy, tmp_path, monkeypatch):
    from rwhe_graph.io.readers import native

    def broken(problem, target):
        (Path(target) / "dataset.json").write_text("{")  # half of the output
        raise CalibrationError("disk full (simulated)")

    folder = copy("csv")
    monkeypatch.setattr(native, "write", broken)
    out = tmp_path / "converted"
    code, _, err = cli("convert", folder, out)
    error_line(code, err, "disk full")
    assert not out.exists()
    assert not [p.name for p in tmp_path.iterdir() if "rwhe-tmp" in p.name]
