"""Dataset loaders and writers: the paper's layout and the native ``dataset.json``.

Conventions are converted here, once: files may give ``base_T_hand`` (what robot
controllers report) and the problem always holds ``hand_T_base`` (the paper's B).
IO never does math beyond that.

The paper's layout (the authors' program, github amy-tabb/RWHEC-Tabb-AhmadYousef)::

    calibration_object.txt   chess_mm_height S_h / chess_mm_width S_w /
                             chess_height ROWS / chess_width COLS (order matters)
    robot_cali.txt           N, then N 4x4 matrices hand_T_base (B_i), row-major,
                             whitespace separated
    images/cameraK/*         one image per stop, sorted by file name
    internal_images/cameraK/ optional extra images, for intrinsics only
    ground_truth.json        optional (our simulators write it)
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import CalibrationError
from .geometry import invert, rotation_problem
from .problem import Board, Camera, Observation, Problem, Stop

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm"}
NATIVE_FILE = "dataset.json"
GROUND_TRUTH_FILE = "ground_truth.json"


def load_dataset(path: str | os.PathLike) -> Problem:
    """Load a dataset folder in either layout (native if it has ``dataset.json``)."""
    folder = Path(path)
    if not folder.is_dir():
        raise CalibrationError(f"{folder}: no such dataset folder")
    if (folder / NATIVE_FILE).exists():
        return load_native(folder)
    if any((folder / name).exists() for name in ("robot_cali.txt", "calibration_object.txt",
                                                  "images")):
        return load_paper_layout(folder)
    raise CalibrationError(
        f"{folder}: not a dataset: expected {NATIVE_FILE} (native layout) or robot_cali.txt,"
        " calibration_object.txt and images/ (the paper's layout)")


# -- the paper's layout ------------------------------------------------------

def _read_numbers(path: Path) -> list[str]:
    try:
        return path.read_text().split()
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read ({exc.strerror})") from None


def read_calibration_object(path: Path) -> Board:
    tokens = _read_numbers(path)
    values = []
    for tok in tokens:
        try:
            values.append(float(tok))
        except ValueError:
            continue  # the labels (chess_mm_height ...) are ignored, the order matters
    if len(values) < 4:
        raise CalibrationError(
            f"{path}: expected four values (square height, square width, chess_height,"
            f" chess_width), found {len(values)}")
    square_h, square_w, rows, cols = values[:4]
    if rows != int(rows) or cols != int(cols):
        raise CalibrationError(f"{path}: chess_height and chess_width must be whole numbers")
    return Board(rows=int(rows), cols=int(cols), square=square_w,
                 square_height=None if square_h == square_w else square_h)


def read_robot_cali(path: Path) -> list[np.ndarray]:
    """``robot_cali.txt`` -> list of hand_T_base (B_i)."""
    if not path.exists():
        raise CalibrationError(
            f"{path}: missing; the paper's layout needs robot_cali.txt with the robot poses"
            " (N, then N 4x4 hand_T_base matrices)")
    tokens = _read_numbers(path)
    try:
        values = [float(t) for t in tokens]
    except ValueError as exc:
        raise CalibrationError(f"{path}: non-numeric entry ({exc})") from None
    if not values or values[0] != int(values[0]) or values[0] < 0:
        raise CalibrationError(f"{path}: must start with the number of robot poses")
    n = int(values[0])
    if len(values) - 1 != 16 * n:
        raise CalibrationError(
            f"{path}: header says {n} poses ({16 * n} numbers) but {len(values) - 1} numbers"
            " follow")
    return [np.array(values[1 + 16 * i: 17 + 16 * i]).reshape(4, 4) for i in range(n)]


def _camera_dirs(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    dirs = [d for d in folder.iterdir() if d.is_dir() and d.name.startswith("camera")]

    def key(d: Path):
        suffix = d.name[len("camera"):]
        return (0, int(suffix), "") if suffix.isdigit() else (1, 0, d.name)

    return sorted(dirs, key=key)


def _images_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def load_paper_layout(folder: Path) -> Problem:
    board_file = folder / "calibration_object.txt"
    if not board_file.exists():
        raise CalibrationError(f"{board_file}: missing; it describes the chessboard")
    board = read_calibration_object(board_file)
    robot_file = folder / "robot_cali.txt"
    hand_T_bases = read_robot_cali(robot_file)
    cam_dirs = _camera_dirs(folder / "images")
    if not cam_dirs:
        raise CalibrationError(f"{folder / 'images'}: no camera folders (images/camera0/...)")
    cameras, stops = [], [Stop(hand_T_base=b) for b in hand_T_bases]
    for cam_dir in cam_dirs:
        images = _images_in(cam_dir)
        if len(images) != len(hand_T_bases):
            raise CalibrationError(
                f"{cam_dir}: {len(images)} images but {robot_file.name} has"
                f" {len(hand_T_bases)} robot poses; each stop needs one image per camera")
        cameras.append(Camera(name=cam_dir.name))
        for stop, image in zip(stops, images):
            stop.observations[cam_dir.name] = Observation(image=image)
    internal = {d.name: _images_in(d) for d in _camera_dirs(folder / "internal_images")}
    return Problem(board=board, cameras=cameras, stops=stops, source=str(folder),
                   internal_images={k: v for k, v in internal.items() if k in
                                    [c.name for c in cameras]},
                   ground_truth=read_ground_truth(folder))


def write_paper_layout(problem: Problem, folder: str | os.PathLike) -> None:
    """Write ``calibration_object.txt`` and ``robot_cali.txt`` (images are the caller's)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    b = problem.board
    sh = b.square if b.square_height is None else b.square_height
    write_text_atomic(folder / "calibration_object.txt",
                       f"chess_mm_height {sh!r}\nchess_mm_width {b.square!r}\n"
                       f"chess_height {b.rows}\nchess_width {b.cols}\n")
    lines = [str(len(problem.stops))]
    for stop in problem.stops:
        lines += [" ".join(repr(float(v)) for v in row) for row in stop.hand_T_base]
    write_text_atomic(folder / "robot_cali.txt", "\n".join(lines) + "\n")
    if problem.ground_truth is not None:
        write_json_atomic(folder / GROUND_TRUTH_FILE, problem.ground_truth)


# -- the native layout -------------------------------------------------------

def _matrix(value, what: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CalibrationError(f"{what}: not a numeric matrix") from None


def load_native(folder: Path) -> Problem:
    path = folder / NATIVE_FILE
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{path}: invalid JSON ({exc})") from None
    where = str(path)
    try:
        bd = doc["board"]
        rows, cols = int(bd["rows"]), int(bd["cols"])
        # Odd boards have a colour-fixed origin; that is the native layout's default.
        order = bd.get("corner_order", "black-corner" if (rows + cols) % 2 else "paper")
        board = Board(rows=rows, cols=cols, square=float(bd["square"]),
                      square_height=bd.get("square_height"), kind=bd.get("type", "chessboard"),
                      corner_order=order)
        cameras = [Camera(name=c["name"],
                          image_size=tuple(c["image_size"]) if c.get("image_size") else None,
                          K=c.get("K"), dist=c.get("dist")) for c in doc["cameras"]]
        raw_stops = doc["stops"]
    except KeyError as exc:
        raise CalibrationError(f"{where}: missing key {exc}") from None
    stops = []
    for i, s in enumerate(raw_stops):
        if "hand_T_base" in s:
            hand_T_base = _matrix(s["hand_T_base"], f"{where}: stop {i}: hand_T_base")
        elif "base_T_hand" in s:
            base_T_hand = _matrix(s["base_T_hand"], f"{where}: stop {i}: base_T_hand")
            problem = rotation_problem(base_T_hand)
            if problem:
                raise CalibrationError(f"{where}: stop {i}: base_T_hand: {problem}")
            hand_T_base = invert(base_T_hand)
        else:
            raise CalibrationError(f"{where}: stop {i} has neither hand_T_base nor base_T_hand")
        observations: dict[str, Observation] = {}
        for cam, rel in (s.get("images") or {}).items():
            if rel is not None:
                observations.setdefault(cam, Observation()).image = folder / rel
        for cam, pose in (s.get("camera_T_world") or {}).items():
            if pose is not None:
                observations.setdefault(cam, Observation()).camera_T_world = _matrix(
                    pose, f"{where}: stop {i}, camera {cam}: camera_T_world")
        for cam, corners in (s.get("corners") or {}).items():
            if corners is not None:
                observations.setdefault(cam, Observation()).corners = np.asarray(corners, float)
        stops.append(Stop(hand_T_base=hand_T_base, observations=observations))
    internal = {cam: [folder / p for p in paths]
                for cam, paths in (doc.get("internal_images") or {}).items()}
    return Problem(board=board, cameras=cameras, stops=stops, mount=doc.get("mount", "eye-in-hand"),
                   units=doc.get("units", "mm"), source=where, internal_images=internal,
                   ground_truth=read_ground_truth(folder))


def problem_to_native(problem: Problem, folder: Path) -> dict:
    """The ``dataset.json`` document; image paths relative to ``folder`` where possible."""
    def rel(p: Path) -> str:
        try:
            return str(Path(p).resolve().relative_to(folder.resolve()))
        except ValueError:
            return str(p)

    b = problem.board
    board = {"type": b.kind, "rows": b.rows, "cols": b.cols, "square": b.square,
             "corner_order": b.corner_order}
    if b.square_height is not None:
        board["square_height"] = b.square_height
    cameras = []
    for c in problem.cameras:
        entry: dict = {"name": c.name}
        if c.image_size is not None:
            entry["image_size"] = list(c.image_size)
        if c.K is not None:
            entry["K"] = c.K.tolist()
        if c.dist is not None:
            entry["dist"] = c.dist.tolist()
        cameras.append(entry)
    stops = []
    for s in problem.stops:
        entry = {"hand_T_base": s.hand_T_base.tolist()}
        images = {k: rel(o.image) for k, o in s.observations.items() if o.image is not None}
        poses = {k: o.camera_T_world.tolist() for k, o in s.observations.items()
                 if o.camera_T_world is not None}
        corners = {k: o.corners.tolist() for k, o in s.observations.items()
                   if o.corners is not None}
        for key, value in (("images", images), ("camera_T_world", poses), ("corners", corners)):
            if value:
                entry[key] = value
        stops.append(entry)
    doc = {"units": problem.units, "mount": problem.mount.name, "board": board, "cameras": cameras,
           "stops": stops}
    if problem.internal_images:
        doc["internal_images"] = {k: [rel(p) for p in v] for k, v in problem.internal_images.items()}
    return doc


def write_native(problem: Problem, folder: str | os.PathLike) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_json_atomic(folder / NATIVE_FILE, problem_to_native(problem, folder))
    if problem.ground_truth is not None:
        write_json_atomic(folder / GROUND_TRUTH_FILE, problem.ground_truth)


def read_ground_truth(folder: Path) -> dict | None:
    path = folder / GROUND_TRUTH_FILE
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{path}: invalid JSON ({exc})") from None


# -- atomic writers ----------------------------------------------------------

def write_text_atomic(path: Path, text: str) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        _public(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_csv_atomic(path: str | os.PathLike, rows: list[dict], fields: list[str]) -> None:
    """Rows (dicts) as CSV with these columns, written atomically; other keys are left out."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(Path(path), buf.getvalue())


def _public(path) -> None:
    """mkstemp makes 0600 files; give the result the mode a plain open() would."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def write_json_atomic(path: str | os.PathLike, data) -> None:
    """Write JSON so that ``path`` holds either the old file or the whole new one."""
    path = Path(path)
    if not path.parent.exists():
        raise CalibrationError(f"{path}: folder {path.parent} does not exist")
    write_text_atomic(path, json.dumps(data, indent=1, default=_json_default) + "\n")


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj)}")
