"""Bounds on every input, in one place: what the readers, the data model and the image
decoder accept.  Generous for real data, small enough that no input can ask for an
allocation of more than a few hundred MiB or a number that overflows in the math.

README "Errors" lists them; a value outside a bound is a :class:`~.CalibrationError`
that names the file, the key or line, and the bound.
"""

from __future__ import annotations

#: Robot stops in one dataset (the baselines' memory is linear in them).
MAX_STOPS = 100_000
#: Cameras in one dataset.
MAX_CAMERAS = 64
#: Length of a camera name (it becomes a folder, a key and an entity path).
MAX_NAME_LENGTH = 128
#: Inner corners along one side of a chessboard, and points of any target.
MIN_BOARD_SIDE = 2
MAX_BOARD_SIDE = 1_000
MAX_BOARD_POINTS = 100_000
#: A board square (and any length on a target), dataset units: (0, 1e6].
MAX_SQUARE = 1e6
#: Any translation in a pose, dataset units (1e9 mm is 1000 km).
MAX_TRANSLATION = 1e9
#: Largest deviation of a rotation from orthonormal (= geometry.ROTATION_TOLERANCE).
ROTATION_TOLERANCE = 1e-4
#: Pixel coordinates of a corner, focal lengths and principal points, pixels.
MAX_PIXEL = 1e6
#: Focal lengths, pixels: [1, MAX_PIXEL].
MIN_FOCAL = 1.0
#: OpenCV's distortion vector lengths, and the size of any coefficient.
DIST_LENGTHS = (4, 5, 8, 12, 14)
MAX_DIST_COEFFICIENT = 1e4

#: Files: a JSON document, a text file (robot_cali.txt ...), an image.
MAX_JSON_BYTES = 256 * 2**20
MAX_TEXT_BYTES = 64 * 2**20
MAX_IMAGE_BYTES = 256 * 2**20
#: Nesting of a JSON document (dataset.json needs 6).
MAX_JSON_DEPTH = 32
#: Image sides and area, pixels.  OpenCV's chessboard detector needs 15 px a side.
MIN_IMAGE_SIDE = 16
MAX_IMAGE_SIDE = 65_535
MAX_IMAGE_PIXELS = 100_000_000
#: Images in one camera folder of the paper's layout (stops + internal images).
MAX_IMAGES = MAX_STOPS
#: What one image may decode to, bytes: width x height x channels x bytes per sample as
#: its decoder holds it, from its header (io/image_headers.py reads the header of every
#: format it decodes): 12 megapixels of 16-bit RGBA (92 MiB) pass, a 10000 x 10000 one
#: (763 MiB) or an HDR of 9000 x 9000 (927 MiB) is refused.
MAX_DECODED_BYTES = 256 * 2**20
#: What decoding one image may take, beyond the file's own bytes: the decoder's buffers
#: (measured up to 1.37 x the decoded bytes, JPEG 2000; 2 bytes a pixel for grey images,
#: within MAX_IMAGE_PIXELS) and the grey copy.  tests/io/test_resources.py measures it.
DECODE_MEMORY = 3 * MAX_DECODED_BYTES // 2
#: The smallest address-space limit (ulimit -v) rwhe starts under: below it gtsam,
#: OpenCV, OpenBLAS and rerun fail while loading (or crash) where no handler can speak.
MIN_ADDRESS_SPACE = 1_280 * 2**20
#: The smallest limit of open files (ulimit -n) rwhe starts under (rerun's runtime
#: aborts below 9, Python's tempfile fails below 12); worker processes need more, and
#: a pool that cannot get them says so (io/workers.py).
MIN_OPEN_FILES = 16

#: Other tools' layouts (readers/visp.py, easy_handeye.py, rosbag.py, common.py): a YAML
#: file (ViSP's pose files, easy_handeye's samples, a ROS 2 bag's metadata.yaml), its
#: nesting and its values, an alias counted as the values it stands for (a "billion
#: laughs" document is refused, never expanded); ViSP's camera XML (no DTD, no
#: entities); rwhe.json beside a layout.
MAX_YAML_BYTES = 16 * 2**20
MAX_YAML_DEPTH = 32
#: Values (keys included) of one YAML document, aliases expanded: a ViSP pose file
#: has 10, a bag's metadata.yaml ~30 a topic, an easy_handeye sample ~41 (so about
#: 4,800 samples).  Counting them costs ~5 us each, before anything is built.
MAX_YAML_NODES = 200_000
MAX_XML_BYTES = 4 * 2**20
#: A robot's URDF file (tens of kB for an arm; its meshes are separate files, never read).
MAX_URDF_BYTES = 16 * 2**20
MAX_SETTINGS_BYTES = 2**20
#: One line of a text layout of poses (RWHE-Calib's, the CSV): 16 numbers at most.
MAX_POSE_LINE_CHARS = 4096
#: A ROS bag (all its files), the tf samples kept from it, and the largest tolerance
#: between an image's stamp and a tf sample, seconds.
MAX_BAG_BYTES = 64 * 2**30
MAX_TF_SAMPLES = 5_000_000
MAX_TOLERANCE_S = 60.0
#: A rotation vector's (ViSP's theta-u) components, radians.
MAX_ROTATION_VECTOR = 1e3
#: Joints of a robot model (model/kinematics.py), and the size of any DH angle, radians.
MAX_JOINTS = 64
MAX_DH_ANGLE = 1e3

#: Geodesic sigmas: rotation degrees in [1e-6, 180], translation in [1e-9, 1e9].
ROTATION_SIGMA_DEG = (1e-6, 180.0)
TRANSLATION_SIGMA = (1e-9, 1e9)


def describe() -> dict[str, object]:
    """The bounds by name (for the README and the tests)."""
    return {k: v for k, v in globals().items() if k.isupper()}
