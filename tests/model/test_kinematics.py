"""Robot models: forward kinematics against known poses and an independent DH product, the
analytic Jacobians against central differences, identifiability, URDF, bad input."""

import math

import gtsam
import numpy as np
import pytest

from rwhe_graph.errors import CalibrationError
from rwhe_graph.model.geometry import invert
from rwhe_graph.model.kinematics import (
    DHModel,
    URDFModel,
    identifiable,
    robot_model,
)

PI = math.pi
# The published UR5e standard-DH table, mm and rad.
UR5E_LINKS = [(162.5, 0.0, PI / 2), (0.0, -425.0, 0.0), (0.0, -392.2, 0.0),
              (133.3, 0.0, PI / 2), (99.7, 0.0, -PI / 2), (99.6, 0.0, 0.0)]


def dh_doc(links, convention="standard", units="mm", offsets=None):
    offsets = offsets or [0.0] * len(links)
    return {"model": "dh", "convention": convention, "units": units,
            "links": [{"d": d, "a": a, "alpha": alpha, "offset": o}
                      for (d, a, alpha), o in zip(links, offsets)]}


UR5E = dh_doc(UR5E_LINKS)
# Not a real robot: every link has all four parameters, offsets and a last a and alpha.
GENERAL = dh_doc([(120.0, 30.0, PI / 2), (15.0, -400.0, 0.1), (-20.0, -350.0, -0.05),
                  (110.0, 5.0, PI / 2), (90.0, -8.0, -PI / 2), (80.0, 12.0, 0.3)],
                 offsets=[0.1, -PI / 2, 0.2, 0.05, -0.3, 0.4])


def rot(axis, angle):
    pose = np.eye(4)
    pose[:3, :3] = gtsam.Rot3.Rodrigues(np.asarray(axis, float) * angle).matrix()
    return pose


def trans(vector):
    pose = np.eye(4)
    pose[:3, 3] = vector
    return pose


def plain_standard_dh(doc, q):
    """base_T_hand by the textbook product, independent of the model's chain."""
    base_T_hand = np.eye(4)
    for link, angle in zip(doc["links"], q):
        base_T_hand = (base_T_hand @ rot([0, 0, 1], angle + link["offset"])
                       @ trans([link["a"], 0, link["d"]]) @ rot([1, 0, 0], link["alpha"]))
    return base_T_hand


def to_modified(doc):
    """The same robot as a modified (Craig) table: link i takes alpha_{i-1}, a_{i-1}; the
    standard table's last a and alpha are then left over as a tool transform."""
    links = doc["links"]
    shifted = [{"d": link["d"], "offset": link["offset"],
                "a": links[i - 1]["a"] if i else 0.0,
                "alpha": links[i - 1]["alpha"] if i else 0.0} for i, link in enumerate(links)]
    return {**doc, "convention": "modified", "links": shifted}


def numerical_jacobian(model, q, delta, step=1e-6):
    """(6, P) central differences of Log(base_T_hand(delta)^-1 base_T_hand(delta + e))."""
    hand_T_base = invert(model.base_T_hand(q, delta))
    columns = []
    for e in np.eye(len(delta)) * step:
        plus = gtsam.Pose3.Logmap(gtsam.Pose3(hand_T_base @ model.base_T_hand(q, delta + e)))
        minus = gtsam.Pose3.Logmap(gtsam.Pose3(hand_T_base @ model.base_T_hand(q, delta - e)))
        columns.append((plus - minus) / (2 * step))
    return np.column_stack(columns)


def random_delta(model, rng, angle=0.02, length=2.0):
    return np.where(model.angular, rng.normal(scale=angle, size=model.n_parameters),
                    rng.normal(scale=length, size=model.n_parameters))


# -- DH forward kinematics ---------------------------------------------------------------

def test_ur5e_zero_pose_matches_published_dh():
    model = DHModel.from_dict(UR5E)
    expected = np.array([[1.0, 0, 0, -817.2], [0, 0, -1, -232.9], [0, 1, 0, 62.8], [0, 0, 0, 1]])
    np.testing.assert_allclose(model.base_T_hand(np.zeros(6)), expected, atol=1e-9)
    np.testing.assert_allclose(model.hand_T_base(np.zeros(6)), invert(expected), atol=1e-9)


@pytest.mark.parametrize("doc", [UR5E, GENERAL], ids=["ur5e", "general"])
def test_standard_dh_matches_the_plain_product(doc, rng):
    model = DHModel.from_dict(doc)
    Q = rng.uniform(-PI, PI, size=(7, 6))
    expected = np.stack([plain_standard_dh(doc, q) for q in Q])
    np.testing.assert_allclose(model.base_T_hands(Q), expected, atol=1e-9)
    np.testing.assert_allclose(model.hand_T_bases(Q), [invert(p) for p in expected], atol=1e-9)
    for q, pose in zip(Q, expected):
        np.testing.assert_allclose(model.base_T_hand(q), pose, atol=1e-9)


def test_modified_dh_agrees_with_standard(rng):
    Q = rng.uniform(-PI, PI, size=(6, 6))
    # UR5e's last a and alpha are zero: the two tables give the same flange pose.
    standard, modified = DHModel.from_dict(UR5E), DHModel.from_dict(to_modified(UR5E))
    np.testing.assert_allclose(modified.base_T_hands(Q), standard.base_T_hands(Q), atol=1e-9)
    # Otherwise they differ by the standard table's last Tx(a_n) Rx(alpha_n), a constant tool.
    last = GENERAL["links"][-1]
    tool = trans([last["a"], 0, 0]) @ rot([1, 0, 0], last["alpha"])
    standard, modified = DHModel.from_dict(GENERAL), DHModel.from_dict(to_modified(GENERAL))
    np.testing.assert_allclose(modified.base_T_hands(Q) @ tool, standard.base_T_hands(Q),
                               atol=1e-9)


def test_units_convert_once_and_to_dict_keeps_the_file_form(rng):
    in_metres = dh_doc([(d / 1000, a / 1000, alpha) for d, a, alpha in UR5E_LINKS], units="m")
    model_m, model_mm = DHModel.from_dict(in_metres, units="mm"), DHModel.from_dict(UR5E)
    q = rng.uniform(-PI, PI, 6)
    np.testing.assert_allclose(model_m.base_T_hand(q), model_mm.base_T_hand(q), atol=1e-9)
    written = model_m.to_dict()
    assert {k: v for k, v in written.items() if k != "links"} == \
        {k: v for k, v in in_metres.items() if k != "links"}
    for got, given in zip(written["links"], in_metres["links"]):
        assert got == pytest.approx(given, abs=1e-15)


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_to_dict_applies_the_deviations(convention, rng):
    doc = GENERAL if convention == "standard" else to_modified(GENERAL)
    model = DHModel.from_dict({**doc, "name": "arm", "units": "m"}, units="mm")
    delta = random_delta(model, rng)
    corrected = DHModel.from_dict(model.to_dict(delta), units="mm")
    assert model.to_dict(delta)["name"] == "arm" and model.to_dict(delta)["units"] == "m"
    Q = rng.uniform(-PI, PI, size=(5, 6))
    np.testing.assert_allclose(corrected.base_T_hands(Q), model.base_T_hands(Q, delta),
                               atol=1e-9)
    assert model.to_dict(delta)["links"][1]["a"] == pytest.approx(
        doc["links"][1]["a"] + delta[model.index(["link2.a"])[0]] / 1000)


def test_parameter_names_and_kinds():
    model = DHModel.from_dict(UR5E)
    assert model.names[:4] == ("joint1.offset", "link1.d", "link1.a", "link1.alpha")
    assert len(model.names) == 24 and model.joint_names[2] == "joint3"
    assert model.angular[:4].tolist() == [True, False, False, True]
    np.testing.assert_allclose(model.sigmas(0.001, 0.5)[:4], [0.001, 0.5, 0.5, 0.001])


# -- Jacobians ---------------------------------------------------------------------------

@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_dh_jacobian_matches_numerical(convention, seed):
    rng = np.random.default_rng(seed)
    model = DHModel.from_dict(GENERAL if convention == "standard" else to_modified(GENERAL))
    q, delta = rng.uniform(-PI, PI, 6), random_delta(model, rng, 0.05, 5.0)
    analytic = model.jacobian(q, delta)
    np.testing.assert_allclose(analytic, numerical_jacobian(model, q, delta),
                               atol=1e-6 * np.abs(analytic).max())


def test_batched_forwards_equal_one_stop_at_a_time(rng):
    model = DHModel.from_dict(GENERAL)
    Q, delta = rng.uniform(-PI, PI, size=(9, 6)), random_delta(model, rng)
    poses, jacobians = model.forwards(Q, delta)
    for q, pose, jacobian in zip(Q, poses, jacobians):
        np.testing.assert_allclose(pose, model.base_T_hand(q, delta), atol=1e-9)
        np.testing.assert_allclose(jacobian, model.jacobian(q, delta), atol=1e-9)
    np.testing.assert_allclose(model.jacobians(Q, delta), jacobians)


def test_prismatic_dh_link(rng):
    doc = dh_doc([(100.0, 20.0, PI / 2), (0.0, 50.0, 0.2), (30.0, 10.0, 0.0)])
    doc["links"][1] = {"joint": "prismatic", "theta": 0.3, "a": 50.0, "alpha": 0.2,
                       "offset": 40.0}
    model = DHModel.from_dict(doc)
    assert model.names[4:8] == ("joint2.offset", "link2.theta", "link2.a", "link2.alpha")
    q = np.array([0.4, 25.0, -0.7])
    # The prismatic reading adds to d: the same pose as a revolute table with d = q + offset.
    as_revolute = dh_doc([(100.0, 20.0, PI / 2), (65.0, 50.0, 0.2), (30.0, 10.0, 0.0)],
                         offsets=[0.0, 0.3, 0.0])
    np.testing.assert_allclose(model.base_T_hand(q),
                               plain_standard_dh(as_revolute, [0.4, 0.0, -0.7]), atol=1e-9)
    delta = random_delta(model, rng)
    np.testing.assert_allclose(model.jacobian(q, delta), numerical_jacobian(model, q, delta),
                               atol=1e-6 * np.abs(model.jacobian(q, delta)).max())


def test_forward_function_restricts_the_parameters(rng):
    model = DHModel.from_dict(GENERAL)
    free = ["joint2.offset", "link3.a", "link4.alpha"]
    held = random_delta(model, rng)
    forward = model.forward_function(free, held)
    q, values = rng.uniform(-PI, PI, 6), np.array([0.01, 1.5, -0.02])
    pose, jacobian = forward(q, values)
    full = model.expand(values, free, held)
    np.testing.assert_allclose(pose, model.base_T_hand(q, full))
    np.testing.assert_allclose(jacobian, model.jacobian(q, full)[:, model.index(free)])


# -- identifiability ---------------------------------------------------------------------

def test_ur5e_identifiability(rng):
    model = DHModel.from_dict(UR5E)
    result = model.identifiability(rng.uniform(-PI, PI, size=(25, 6)))
    for name in ("joint1.offset", "link1.d"):
        assert "base frame" in result.held[name]
    for name in ("joint6.offset", "link6.d", "link6.a", "link6.alpha"):
        assert "hand (tool) frame" in result.held[name]
    # Joints 2-4 are parallel: only the sum of their d's shows.
    assert "redundant with link2.d" in result.held["link3.d"]
    assert "redundant with link2.d" in result.held["link4.d"]
    for name in ("joint2.offset", "joint3.offset", "joint4.offset", "link2.a", "link3.a",
                 "link1.a", "link5.d"):
        assert name in result.free
    assert set(result.free) | set(result.held) == set(model.names)
    assert len(result.free) == 16 and result.singular_values.shape == (16,)
    assert np.isfinite(result.condition) and result.condition < 1e3
    np.testing.assert_array_equal(result.free_index, model.index(result.free))


def test_identifiable_takes_plain_stacks(rng):
    """The function behind the method: a stack from anywhere, with its own row scale."""
    model = DHModel.from_dict(GENERAL)
    poses, jacobians = model.forwards(rng.uniform(-PI, PI, size=(20, 6)))
    result = identifiable(jacobians, poses, model.names, length_scale=500.0)
    assert "joint1.offset" in result.held and "link2.a" in result.free
    # One stop is not enough to tell a mid-chain length from the frames.
    single = identifiable(jacobians[:1], poses[:1], model.names)
    assert not single.free


# -- URDF --------------------------------------------------------------------------------

def urdf_from_dh(links, with_extras=True, prismatic=None):
    """A URDF of the standard-DH robot: joint i's origin is link i-1's Tz(d) Tx(a) Rx(alpha)
    (xyz (a, 0, d) in metres, rpy (alpha, 0, 0)), a fixed flange joint the last link's."""
    parts = ['<?xml version="1.0"?>', '<robot name="dh_arm">', '<link name="world"/>',
             '<link name="base"/>']
    if with_extras:
        parts += ['<joint name="world_base" type="fixed"><parent link="world"/>'
                  '<child link="base"/><origin xyz="1 2 3" rpy="0.1 0.2 0.3"/></joint>',
                  '<link name="camera_mount"/>',
                  '<joint name="mount" type="fixed"><parent link="base"/>'
                  '<child link="camera_mount"/><origin xyz="0 0 1"/></joint>']
    parent, origin = "base", (0.0, 0.0, 0.0)
    for i, (d, a, alpha) in enumerate(links):
        kind = "prismatic" if prismatic == i else "revolute"
        parts += [f'<link name="link{i + 1}"><visual><geometry><mesh filename="missing.stl"/>'
                  '</geometry></visual></link>',
                  f'<joint name="j{i + 1}" type="{kind}"><parent link="{parent}"/>'
                  f'<child link="link{i + 1}"/>'
                  f'<origin xyz="{origin[0] / 1000} 0 {origin[1] / 1000}" rpy="{origin[2]} 0 0"/>'
                  '<axis xyz="0 0 1"/><limit lower="-6.3" upper="6.3" effort="1" velocity="1"/>'
                  '</joint>']
        parent, origin = f"link{i + 1}", (a, d, alpha)
    parts += ['<link name="flange"/>',
              f'<joint name="flange_joint" type="fixed"><parent link="{parent}"/>'
              f'<child link="flange"/><origin xyz="{origin[0] / 1000} 0 {origin[1] / 1000}"'
              f' rpy="{origin[2]} 0 0"/></joint>', '</robot>']
    return "\n".join(parts)


@pytest.fixture
def ur5e_urdf(tmp_path):
    pytest.importorskip("yourdfpy")
    path = tmp_path / "ur5e.urdf"
    path.write_text(urdf_from_dh(UR5E_LINKS))
    return path


def test_urdf_agrees_with_dh(ur5e_urdf, rng):
    model = URDFModel.from_file(ur5e_urdf, base="base", hand="flange", units="mm")
    assert model.joint_names == ("j1", "j2", "j3", "j4", "j5", "j6")
    assert model.names[:3] == ("j1.offset", "j1.origin.rx", "j1.origin.ry")
    assert model.n_parameters == 42
    Q = rng.uniform(-PI, PI, size=(6, 6))
    np.testing.assert_allclose(model.base_T_hands(Q), DHModel.from_dict(UR5E).base_T_hands(Q),
                               atol=1e-9)
    in_metres = URDFModel.from_file(ur5e_urdf, base="base", hand="flange", units="m")
    np.testing.assert_allclose(in_metres.base_T_hands(Q)[:, :3, 3],
                               model.base_T_hands(Q)[:, :3, 3] / 1000, atol=1e-12)
    # From the world link, the fixed joint above the base comes first.
    from_world = URDFModel.from_file(ur5e_urdf, base="world", hand="flange")
    world_T_base = trans([1000.0, 2000.0, 3000.0])
    world_T_base[:3, :3] = gtsam.Rot3.RzRyRx(0.1, 0.2, 0.3).matrix()
    np.testing.assert_allclose(from_world.base_T_hands(Q), world_T_base @ model.base_T_hands(Q),
                               atol=1e-6)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_urdf_jacobian_matches_numerical(tmp_path, seed):
    pytest.importorskip("yourdfpy")
    rng = np.random.default_rng(seed)
    path = tmp_path / "arm.urdf"
    path.write_text(urdf_from_dh([(120.0, 30.0, PI / 2), (15.0, -400.0, 0.1),
                                  (-20.0, -350.0, -0.05), (110.0, 5.0, PI / 2)], prismatic=2))
    model = URDFModel.from_file(path, base="world", hand="flange")
    q = rng.uniform(-PI, PI, model.n_joints)
    q[2] = rng.uniform(-100, 100)
    # Large origin perturbations, so that Exp's right Jacobian is far from the identity.
    delta = random_delta(model, rng, 0.3, 20.0)
    analytic = model.jacobian(q, delta)
    np.testing.assert_allclose(analytic, numerical_jacobian(model, q, delta),
                               atol=1e-6 * np.abs(analytic).max())


def test_urdf_to_dict_is_the_corrected_robot(ur5e_urdf, tmp_path, rng):
    model = URDFModel.from_file(ur5e_urdf, base="base", hand="flange")
    delta = random_delta(model, rng, 0.01, 1.0)
    doc = model.to_dict(delta)
    assert (doc["model"], doc["base"], doc["hand"]) == ("urdf", "base", "flange")
    assert doc["file"] == str(ur5e_urdf)
    # Write the corrected origins into the file: its nominal robot is the corrected one.
    text = ur5e_urdf.read_text().splitlines()
    for name, origin in doc["joint_origins"].items():
        at = next(i for i, line in enumerate(text) if f'<joint name="{name}"' in line)
        head, rest = text[at].split("<origin", 1)
        text[at] = (head + f'<origin xyz="{" ".join(map(repr, origin["xyz"]))}"'
                    f' rpy="{" ".join(map(repr, origin["rpy"]))}"/>' + rest.split("/>", 1)[1])
    corrected = tmp_path / "corrected.urdf"
    corrected.write_text("\n".join(text))
    Q = rng.uniform(-PI, PI, size=(5, 6))
    np.testing.assert_allclose(
        URDFModel.from_file(corrected, base="base", hand="flange").base_T_hands(Q),
        model.base_T_hands(Q, delta), atol=1e-6)


def test_urdf_identifiability(ur5e_urdf, rng):
    model = URDFModel.from_file(ur5e_urdf, base="base", hand="flange")
    result = model.identifiability(rng.uniform(-PI, PI, size=(25, 6)))
    for component in ("rx", "ry", "rz", "tx", "ty", "tz"):
        assert "base frame" in result.held[f"j1.origin.{component}"]
    assert "base frame" in result.held["j1.offset"]
    assert "hand (tool) frame" in result.held["j6.offset"]
    # An origin rotation about the joint's own axis is the joint's zero offset.
    assert "redundant with j3.offset" in result.held["j3.origin.rz"]
    assert {"j2.offset", "j3.offset", "j3.origin.tx", "j4.origin.rx"} <= set(result.free)
    # The UR5e's DH-equivalent kinematics: 6 x 4 DH parameters less the 8 held above the
    # hand and the base, plus the 2 the parallel joints' DH cannot express (their tilts).
    assert len(result.free) == 18


def test_urdf_axes_are_directions(ur5e_urdf, rng):
    """A CAD export's rounded axis moves the joint along the axis's direction."""
    longer = ur5e_urdf.with_name("longer.urdf")
    longer.write_text(ur5e_urdf.read_text().replace('<axis xyz="0 0 1"/>',
                                                    '<axis xyz="0 0 1.00001"/>'))
    Q = rng.uniform(-PI, PI, size=(3, 6))
    np.testing.assert_allclose(URDFModel.from_file(longer, "base", "flange").base_T_hands(Q),
                               URDFModel.from_file(ur5e_urdf, "base", "flange").base_T_hands(Q),
                               atol=1e-12)


def test_robot_model_dispatches(ur5e_urdf, rng):
    dh = robot_model(UR5E, units="mm")
    urdf = robot_model({"model": "urdf", "file": ur5e_urdf.name, "base": "base",
                        "hand": "flange"}, units="mm", folder=ur5e_urdf.parent)
    q = rng.uniform(-PI, PI, 6)
    np.testing.assert_allclose(dh.base_T_hand(q), urdf.base_T_hand(q), atol=1e-9)


# -- bad input ---------------------------------------------------------------------------

def _with(doc, change):
    doc = {**doc, "links": [dict(link) for link in doc["links"]]}
    change(doc)
    return doc


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("links"), "missing 'links'"),
    (lambda d: d.update(links=[]), "expected 1..64 links, got 0"),
    (lambda d: d["links"][2].pop("alpha"), "links[2]: missing 'alpha'"),
    (lambda d: d["links"][1].update(a=float("nan")),
     "links[1].a: expected a length in mm, got nan"),
    (lambda d: d["links"][0].update(offset="0"), "links[0].offset: expected an angle in rad"),
    (lambda d: d.update(convention="craig"), "'craig' is not one of 'standard', 'modified'"),
    (lambda d: d.update(units="furlong"), "robot: units: unknown length unit"),
    (lambda d: d.pop("units"), "missing 'units'"),
    (lambda d: d.update(model="screw"), "'screw' is not one of 'dh'"),
    (lambda d: d["links"][3].update(joint="spherical"), "links[3].joint: 'spherical' is not"),
])
def test_bad_dh_tables(change, message):
    with pytest.raises(CalibrationError) as error:
        DHModel.from_dict(_with(UR5E, change))
    assert message in str(error.value)


def test_bad_joint_readings():
    model = DHModel.from_dict(UR5E)
    with pytest.raises(CalibrationError, match="got 5 values, the robot model has 6 joints"):
        model.base_T_hand(np.zeros(5))
    with pytest.raises(CalibrationError, match="NaN or infinite joint readings"):
        model.jacobian([0, 0, math.nan, 0, 0, 0])
    with pytest.raises(CalibrationError, match=r"expected shape \(stops, 6\)"):
        model.base_T_hands(np.zeros((4, 7)))
    with pytest.raises(CalibrationError, match="joint readings of stop 2: NaN"):
        model.forwards(np.r_[np.zeros((2, 6)), [[0, 0, 0, math.inf, 0, 0]]])
    with pytest.raises(CalibrationError, match="kinematic deviations: expected 24 values"):
        model.base_T_hand(np.zeros(6), np.zeros(23))
    with pytest.raises(CalibrationError, match=r"unknown kinematic parameter 'link9\.a'"):
        model.index(["link9.a"])
    with pytest.raises(CalibrationError, match="dataset: unknown length unit"):
        DHModel.from_dict(UR5E, units="yards")


@pytest.mark.parametrize("edit, base, hand, message", [
    (None, "base", "tool0", "no link 'tool0' (the hand); its links are world, base"),
    (None, "flange", "base", "link 'base' is not below link 'flange'"),
    (None, "camera_mount", "flange", "link 'flange' is not below link 'camera_mount'"),
    (('type="revolute"', 'type="floating"'), "base", "flange",
     "joint 'j1' is 'floating'; a calibration chain holds only"),
    (('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>'), "base", "flange",
     "joint 'j1': axis [0.0, 0.0, 0.0] is not a direction"),
    (('xyz="0.0 0 0.1625"', 'xyz="nan 0 0.1625"'), "base", "flange",
     "joint 'j2': origin has NaN or infinite values"),
    (('<axis xyz="0 0 1"/>', '<axis xyz="0 0 1"/><mimic joint="j0"/>'), "base", "flange",
     "joint 'j1' mimics 'j0'; mimic joints are not supported"),
    (("</robot>", "<joint"), "base", "flange", "not a readable URDF file"),
])
def test_bad_urdf(tmp_path, edit, base, hand, message):
    pytest.importorskip("yourdfpy")
    text = urdf_from_dh(UR5E_LINKS)
    if edit:
        assert edit[0] in text
        text = text.replace(edit[0], edit[1], 1)
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    with pytest.raises(CalibrationError) as error:
        URDFModel.from_file(path, base=base, hand=hand)
    assert message in str(error.value)


def test_missing_urdf_file(tmp_path):
    with pytest.raises(CalibrationError, match="no such URDF file"):
        URDFModel.from_file(tmp_path / "nope.urdf", base="base", hand="flange")
