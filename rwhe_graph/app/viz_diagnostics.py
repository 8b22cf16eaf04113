"""rerun logging of what judges a calibration: the estimated robot poses and their
corrections, the outlier tests' statistics, residual histograms, board coverage and the
rotation uncertainty of X and each Z_d.

Called by :mod:`.viz` (which owns the recording and the scene tree); the entities:

    <parent of hand>/hand_estimated            Transform3D per stop: the pose the method
                                               estimated (joint, kinematic), beside hand
    plots/robot_correction/{rotation_deg,translation}    Scalars per stop
    plots/outlier_tests/<test>/<camera|robot>/{statistic,bound}   Scalars per tested stop
    histograms/residuals_px/<cam>              BarChart: corners per residual bin
    histograms/residuals_estimated_px/<cam>    ... through the estimated robot poses
    coverage/<cam>/corners                     Points2D: every stop's detected corners
    coverage/<cam>/image                       LineStrips2D: the image's border
    <frame of X or Z_d>/rotation_uncertainty   Ellipsoids3D at the tips of the frame's
                                               axes: 3-sigma of where rotation error moves them
"""

from __future__ import annotations

import re

import gtsam
import numpy as np

STOP_TIMELINE = "stop"
#: Bins of the residual histograms; the last holds everything above the 99.5th percentile.
HISTOGRAM_BINS = 40


def _hand_link(mount):
    return next(link for link in mount.scene_links if mount.link_source(link) == "B")


def log_estimated_robot(rec, rr, result, paths, size: float) -> None:
    """The hand where the method put it at each stop (beside the robot's own hand) and
    the correction's rotation (deg) and translation (dataset units) on the stop timeline."""
    if not result.estimated_robot_poses:
        return
    mount = result.mount
    link = _hand_link(mount)
    entity = paths.hand.rsplit("/", 1)[0] + "/hand_estimated"
    corrections = result.robot_corrections()
    for i, B in sorted(result.estimated_robot_poses.items()):
        rec.set_time(STOP_TIMELINE, sequence=int(i))
        pose = mount.link_pose(link, None, None, B)
        rec.log(entity, rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]),
                rr.TransformAxes3D(0.6 * size))
        rec.log("plots/robot_correction/rotation_deg", rr.Scalars(corrections[i].rotation_deg))
        rec.log("plots/robot_correction/translation", rr.Scalars(corrections[i].translation))


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_").lower()


def log_test_statistics(rec, rr, result) -> None:
    """Each outlier test's statistic and bound on the stop timeline: every stop's and
    image's where the method tested them all (joint), else its evidence (the flags)."""
    for e in result.outliers.tests or result.outliers.evidence:
        rec.set_time(STOP_TIMELINE, sequence=int(e.stop))
        base = f"plots/outlier_tests/{_slug(e.test)}/{e.camera or 'robot'}"
        rec.log(f"{base}/statistic", rr.Scalars(float(e.statistic)))
        rec.log(f"{base}/bound", rr.Scalars(float(e.bound)))


def log_residual_histograms(rec, rr, result) -> None:
    """Per camera, the corners' residuals (px) through the robot's poses, and through the
    estimated ones where the method estimated them, as bar charts over the same bins."""
    through_robot = result.reprojection_residuals()
    through_estimate = result.reprojection_residuals(estimated=True)
    for cam, mine, estimated in zip(result.problem.camera_names, through_robot,
                                    through_estimate):
        if not mine:
            continue
        values = np.concatenate(list(mine.values()))
        top = max(float(np.percentile(values, 99.5)), 1e-6)
        edges = np.linspace(0.0, top, HISTOGRAM_BINS + 1)
        centres = (edges[:-1] + edges[1:]) / 2
        for key, per_stop, colour in (("residuals_px", mine, [70, 120, 170]),
                                      ("residuals_estimated_px", estimated, [205, 50, 20])):
            if per_stop:
                counts, _ = np.histogram(np.clip(np.concatenate(list(per_stop.values())), 0,
                                                 top), bins=edges)
                rec.log(f"histograms/{key}/{cam}", rr.BarChart(counts, abscissa=centres,
                                                              color=colour), static=True)


def log_coverage(rec, rr, result) -> None:
    """Per camera, the detected corners of every stop as one Points2D (red: a flagged
    image or stop), over the image's border."""
    p = result.problem
    flagged = {(int(i), c) for i, c in result.outliers.images} | \
        {(int(i), c) for i in result.outliers.stops for c in p.camera_names}
    for cam in p.cameras:
        points, colours = [], []
        for i, stop in enumerate(p.stops):
            obs = stop.observations.get(cam.name)
            if obs is None or obs.corners is None:
                continue
            points.append(obs.corners)
            colours += [[230, 40, 40] if (i, cam.name) in flagged else [60, 140, 230]] \
                * len(obs.corners)
        if not points:
            continue
        rec.log(f"coverage/{cam.name}/corners", rr.Points2D(np.concatenate(points), radii=1.5,
                                                            colors=colours), static=True)
        if cam.image_size is not None:
            w, h = cam.image_size
            rec.log(f"coverage/{cam.name}/image", rr.LineStrips2D(
                [[[0, 0], [w, 0], [w, h], [0, h], [0, 0]]], colors=[200, 200, 200]),
                static=True)


def frame_rotation_covariance(covariance: np.ndarray, U: np.ndarray,
                              inverted: bool) -> np.ndarray:
    """(3, 3) covariance (rad^2) of the rotation error of the frame U places, in that
    frame's coordinates, from U's (6, 6) right-perturbation covariance; ``inverted``: the
    frame is placed by U^-1 (parent_T_child = U^-1)."""
    rotation = covariance[:3, :3]
    if not inverted:
        return rotation
    # (U Exp(xi))^-1 = U^-1 Exp(-Ad_U xi): the rotation part of -Ad_U xi is -R_U w.
    return U[:3, :3] @ rotation @ U[:3, :3].T


def tip_covariances(rotation_covariance: np.ndarray, length: float) -> list[np.ndarray]:
    """(3, 3) covariances of the tips of a frame's x, y, z axes (``length`` long) under a
    rotation error of covariance ``rotation_covariance`` (rad^2, in the frame's own
    coordinates): the tip L e_k moves by w x L e_k = -L [e_k]x w."""
    out = []
    for k in range(3):
        e = np.eye(3)[k]
        skew = np.array([[0, -e[2], e[1]], [e[2], 0, -e[0]], [-e[1], e[0], 0]])
        out.append(length ** 2 * skew @ rotation_covariance @ skew.T)
    return out


def covariance_links(result, paths):
    """(entity, link, name, (6, 6) block, U, inverted) of every frame X or a Z_d places in
    the recording: U the symbol's pose, ``inverted`` where the link is its inverse."""
    mount, blocks = result.mount, result.covariance.blocks
    for entity, link, d in paths.links(result.problem.camera_names):
        source = mount.link_source(link)
        name = "X" if source == "X" else f"Z{d}" if source == "Z" else None
        if name is None or name not in blocks:
            continue
        U = result.X if source == "X" else result.Z[d]
        frames = mount.X if source == "X" else mount.Z
        yield entity, link, name, np.asarray(blocks[name]), U, tuple(link) != tuple(frames)


def ellipsoid(cov: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """(1-sigma half sizes (3,), the axes' rotation as x y z w) of a 3x3 covariance."""
    values, vectors = np.linalg.eigh((cov + cov.T) / 2)
    if np.linalg.det(vectors) < 0:
        vectors[:, 0] = -vectors[:, 0]
    q = gtsam.Rot3(vectors).toQuaternion()
    return np.sqrt(np.maximum(values, 0.0)), [q.x(), q.y(), q.z(), q.w()]


def log_rotation_uncertainty(rec, rr, result, paths, size: float) -> None:
    """At the tips of the axes of every frame X and each Z_d place, the 3-sigma ellipsoid of
    where their rotation error moves the tip (flat: a rotation moves a tip across its axis)."""
    if result.covariance is None:
        return
    for entity, link, name, block, U, inverted in covariance_links(result, paths):
        rotation = frame_rotation_covariance(block, U, inverted)
        length = 2 * size if link[1] == "base" else size
        centres, half_sizes, quaternions = [], [], []
        for k, cov in enumerate(tip_covariances(rotation, length)):
            sigmas, q = ellipsoid(cov)
            centres.append(length * np.eye(3)[k])
            # Along the axis the tip does not move: a thin disc, still drawn.
            half_sizes.append(np.maximum(3 * sigmas, 1e-3 * length))
            quaternions.append(q)
        sigma_deg = np.degrees(np.sqrt(np.maximum(np.diag(rotation), 0.0)))
        rec.log(f"{entity}/rotation_uncertainty", rr.Ellipsoids3D(
            centers=centres, half_sizes=half_sizes, quaternions=quaternions,
            colors=[[230, 60, 60], [60, 200, 60], [60, 90, 230]],
            labels=[f"{name} 3-sigma, rotation 1-sigma {s:.3g} deg about {a}"
                    for a, s in zip("xyz", sigma_deg)]), static=True)


def log_diagnostics(rec, rr, result, paths) -> None:
    """Everything above, for one result."""
    size = 2 * result.problem.board.scale
    log_estimated_robot(rec, rr, result, paths, size)
    log_test_statistics(rec, rr, result)
    log_residual_histograms(rec, rr, result)
    log_coverage(rec, rr, result)
    log_rotation_uncertainty(rec, rr, result, paths, size)


def views(camera_names):
    """The blueprint's views of these entities."""
    import rerun.blueprint as rrb

    return [rrb.Vertical(rrb.TimeSeriesView(origin="plots/robot_correction",
                                            name="robot pose correction per stop"),
                         rrb.TimeSeriesView(origin="plots/outlier_tests",
                                            name="outlier test statistics"), name="robot"),
            rrb.Vertical(*[rrb.BarChartView(origin=f"histograms/residuals_px/{n}",
                                            name=f"{n} residuals (px)") for n in camera_names],
                         name="residuals"),
            rrb.Vertical(*[rrb.Spatial2DView(origin=f"coverage/{n}", name=f"{n} coverage")
                           for n in camera_names], name="coverage")]


__all__ = ["HISTOGRAM_BINS", "covariance_links", "ellipsoid", "frame_rotation_covariance",
           "log_coverage", "log_diagnostics", "log_estimated_robot", "log_residual_histograms",
           "log_rotation_uncertainty", "log_test_statistics", "tip_covariances", "views"]
