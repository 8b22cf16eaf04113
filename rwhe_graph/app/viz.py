"""rerun logging: the calibrated scene, every image with its residuals, the LM path.

The math never imports this module.  The tree of entities follows what is rigid
with what (:attr:`.frames.Mount.scene_links`); for eye-in-hand (README "Inspecting
a calibration"; eye-to-hand roots it at ``base``, the cameras fixed under it, the
board under ``base/hand``):

    world                               board frame, RIGHT_HAND_Z_DOWN (z into the board)
    world/board                         Points3D corners + LineStrips3D outline
    world/base                          Transform3D world_T_base (X) + axes
    world/base/hand                     Transform3D base_T_hand, per stop ("stop" timeline)
    world/base/hand/<cam>               Transform3D hand_T_camera (Z^-1) + axes
    world/base/hand/<cam>/image         Pinhole (RDF) + the stop's image
    world/base/hand/<cam>/image/detected      Points2D, detected corners
    world/base/hand/<cam>/image/reprojected   Points2D, through Z B X^-1
    world/base/hand/<cam>/image/residuals     LineStrips2D, coloured by length
    world/truth/...                     the ground-truth frames, when known
    world/rae/triangulated              Points3D, corners triangulated for rae
    world/optimizer/<method>/base       X per LM iteration ("iteration" timeline)
    world/methods/<method>/...          every method's frames (rwhe compare --rerun)
    plots/rmse_per_stop/<cam>           Scalars per stop
    plots/loop_error/{rotation_deg,translation}/<cam>   Scalars per stop: (A_i X)^-1 Z B_i
    <frame of X or Z_d>/uncertainty     Ellipsoids3D, 3-sigma of the frame's origin
    uncertainty                         TextDocument, 1-sigma per axis of X and each Z_d
    <root>/robot_stops                  Points3D per stop, the hand; red where flagged
    outliers                            TextLog per flagged stop or image (stop timeline)
    plots/optimizer/<method>/error      Scalars per LM iteration
    validation/<cam>/<method>/{observed,predicted}   Scalars per held-out stop (rwhe validate)

and :mod:`.viz_diagnostics`' entities: the estimated robot poses and their corrections,
the outlier tests' statistics, residual histograms, board coverage, rotation uncertainty.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..diagnostics.metrics import chain_camera_T_world, project
from ..io import recording_bytes
from ..io.images import read_encoded
from ..io.outputs import OutputPlan
from ..model.frames import mount as mount_named
from ..model.geometry import invert
from . import viz_diagnostics
from .experiment import summary

STOP_TIMELINE = "stop"
ITERATION_TIMELINE = "iteration"
APP_ID = "rwhe-graph"


def _rr():
    # Writing files sends nothing; rerun's analytics are configured off by `rerun analytics
    # disable` (CI) or the tests' own config folder, not by an environment variable.
    import rerun as rr

    return rr


def _transform(rr, a_T_b):
    """Transform3D of child frame b in parent a (rerun's child-to-parent convention)."""
    return rr.Transform3D(translation=a_T_b[:3, 3], mat3x3=a_T_b[:3, :3])


def residual_colors(lengths_px: np.ndarray) -> np.ndarray:
    """Green below 0.5 px, through yellow, to red at 2 px and above."""
    t = np.clip((np.asarray(lengths_px) - 0.5) / 1.5, 0, 1)
    return np.column_stack([255 * np.minimum(1, 2 * t), 255 * np.minimum(1, 2 * (1 - t)),
                            np.zeros_like(t)]).astype(np.uint8)


class Paths:
    """Entity paths of the mount's scene tree (:attr:`.frames.Mount.scene_links`): the tree
    follows what is rigid with what."""

    def __init__(self, mount):
        self.mount = mount
        self.root = mount.scene_root
        self.hand = mount.scene_path("hand")
        self.board = mount.scene_path("board")
        #: where the board's own points live (the triangulated corners go beside them)
        self.board_frame = mount.scene_path(mount.board)

    def camera(self, name: str) -> str:
        return self.mount.scene_path("camera", name)

    def image(self, name: str) -> str:
        return f"{self.camera(name)}/image"

    def links(self, camera_names):
        """(entity path, link, camera index or None) of every logged link, root first."""
        for link in self.mount.scene_links:
            if link[1] == "camera":
                for d, name in enumerate(camera_names):
                    yield self.mount.scene_path("camera", name), link, d
            else:
                yield self.mount.scene_path(link[1]), link, None


def blueprint(camera_names, mount="eye-in-hand"):
    import rerun.blueprint as rrb

    paths = Paths(mount_named(mount))
    images = [rrb.Spatial2DView(origin=paths.image(n), name=n) for n in camera_names]
    per_stop = rrb.Vertical(
        rrb.TimeSeriesView(origin="plots/rmse_per_stop", name="RMSE per stop (px)"),
        rrb.TimeSeriesView(origin="plots/loop_error", name="loop error per stop"),
        rrb.TimeSeriesView(origin="plots/optimizer", name="LM error"), name="per stop")
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(origin=paths.root, name="scene"),
        rrb.Vertical(*images, name="images"),
        rrb.Tabs(per_stop, *viz_diagnostics.views(camera_names)),
        column_shares=[3, 2, 2]))


def log_scene(rec, rr, result, paths: Paths, prefix: str = "", images: bool = True,
              axis_length: float | None = None):
    """Board, base, hand per stop, cameras; ``prefix`` nests it (for several methods)."""
    p = result.problem
    size = axis_length or 2 * p.board.scale
    robot = result.robot_poses()
    mount = p.mount

    def path(s):
        return f"{prefix}{s}" if prefix else s

    for entity, link, d in paths.links(p.camera_names):
        if mount.link_source(link) not in ("X", "Z"):
            continue  # B moves per stop (below); identity links need no transform
        Z = result.Z[d] if d is not None else None
        transform = _transform(rr, mount.link_pose(link, result.X, Z, None))
        if link[1] == "board":  # the board shows its own outline
            rec.log(path(entity), transform, static=True)
        else:
            rec.log(path(entity), transform,
                    rr.TransformAxes3D(size * 2 if link[1] == "base" else size), static=True)
    for cam in p.cameras:
        if cam.K is not None and cam.image_size is not None:
            rec.log(path(paths.image(cam.name)),
                    rr.Pinhole(image_from_camera=cam.K, resolution=list(cam.image_size),
                               camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=size * 2),
                    static=True)
    hand_link = next(link for link in mount.scene_links if mount.link_source(link) == "B")
    for i, B in enumerate(robot):
        rec.set_time(STOP_TIMELINE, sequence=i)
        rec.log(path(paths.hand), _transform(rr, mount.link_pose(hand_link, None, None, B)),
                rr.TransformAxes3D(size))
        if images:
            _log_stop_images(rec, rr, result, paths, i, B)


def _log_stop_images(rec, rr, result, paths, i, B):
    p = result.problem
    points = p.board.points
    for d, cam in enumerate(p.cameras):
        base = paths.image(cam.name)
        obs = p.stops[i].observations.get(cam.name)
        image_path = Path(obs.image) if obs is not None and obs.image is not None else None
        # The checked bytes (a regular file, bounded), never the path: rerun would read
        # whatever is there now.
        data, media = read_encoded(image_path) if image_path is not None else (None, None)
        if media is not None:
            rec.log(base, rr.EncodedImage(contents=data, media_type=media))
        else:
            rec.log(base, rr.Clear(recursive=False))
        if obs is None or obs.corners is None or cam.K is None:
            for child in ("detected", "reprojected", "residuals"):
                rec.log(f"{base}/{child}", rr.Clear(recursive=False))
            continue
        px = project(cam.K, cam.dist, chain_camera_T_world(result.X, result.Z[d], B),
                     points[obs.point_ids])
        lengths = np.linalg.norm(px - obs.corners, axis=1)
        rec.log(f"{base}/detected", rr.Points2D(obs.corners, radii=1.5, colors=[40, 120, 255]))
        rec.log(f"{base}/reprojected", rr.Points2D(px, radii=1.0, colors=[255, 60, 200]))
        rec.log(f"{base}/residuals", rr.LineStrips2D(np.stack([obs.corners, px], axis=1),
                                                     colors=residual_colors(lengths), radii=0.6))
        rec.log(f"plots/rmse_per_stop/{cam.name}",
                rr.Scalars(float(np.sqrt(np.mean(lengths ** 2)))))


def _truth_path(paths: Paths, entity: str) -> str:
    """The ground-truth copy of an entity: ``<root>/truth/<the rest of its path>``."""
    return f"{paths.root}/truth/{entity[len(paths.root) + 1:]}"


def log_truth(rec, rr, result, paths: Paths):
    p = result.problem
    truth = p.mount.truth(p.ground_truth)
    if truth is None:
        return
    true_x, true_zs = truth
    size = 2 * p.board.scale
    for entity, link, d in paths.links(p.camera_names):
        if p.mount.link_source(link) not in ("X", "Z") or (d is not None and d >= len(true_zs)):
            continue
        pose = p.mount.link_pose(link, true_x, true_zs[d] if d is not None else None, None)
        rec.log(_truth_path(paths, entity), _transform(rr, pose),
                rr.TransformAxes3D(size * 2 if link[1] == "base" else size), static=True)
    true_hand_T_bases = p.ground_truth.get("hand_T_base") or [s.hand_T_base for s in p.stops]
    hand_link = next(link for link in p.mount.scene_links if p.mount.link_source(link) == "B")
    for i, hand_T_base in enumerate(true_hand_T_bases):
        rec.set_time(STOP_TIMELINE, sequence=i)
        B = p.mount.robot_pose(np.asarray(hand_T_base, dtype=float))
        rec.log(_truth_path(paths, paths.hand),
                _transform(rr, p.mount.link_pose(hand_link, None, None, B)))


def log_loop_errors(rec, rr, result):
    """Each stop's loop error (A_i X)^-1 Z B_i, per camera, on the stop timeline."""
    for cam, per_stop in zip(result.problem.camera_names, result.metrics.loop_error_per_stop):
        for i, (rotation_deg, translation) in sorted(per_stop.items()):
            rec.set_time(STOP_TIMELINE, sequence=int(i))
            rec.log(f"plots/loop_error/rotation_deg/{cam}", rr.Scalars(rotation_deg))
            rec.log(f"plots/loop_error/translation/{cam}", rr.Scalars(translation))


def log_history(rec, rr, result, paths: Paths, method: str | None = None):
    """The LM error per iteration, and X per iteration where X places a frame on the root."""
    method = method or result.method
    size = 2 * result.problem.board.scale
    mount = result.problem.mount
    x_link = next(link for link in mount.scene_links if mount.link_source(link) == "X")
    for iteration, X, _, error in result.optimizer.history:
        rec.set_time(ITERATION_TIMELINE, sequence=int(iteration))
        rec.log(f"plots/optimizer/{method}/error", rr.Scalars(float(error)))
        if x_link[0] == paths.root:
            rec.log(f"{paths.root}/optimizer/{method}/{x_link[1]}",
                    _transform(rr, mount.link_pose(x_link, X, None, None)),
                    rr.TransformAxes3D(size))


def log_rae(rec, rr, result):
    if result.triangulated is None:
        return
    points = result.triangulated
    points = points[np.all(np.isfinite(points), axis=1)]
    rec.log(f"{Paths(result.problem.mount).board_frame}/rae/triangulated",
            rr.Points3D(points, radii=0.8, colors=[255, 80, 80]), static=True)


def _log_static(rec, rr, problem, paths):
    rec.log(paths.root, rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)
    rec.log(paths.board, rr.Points3D(problem.board.points, radii=1.0, colors=[230, 230, 230]),
            rr.LineStrips3D([problem.board.outline()], colors=[200, 200, 60]), static=True)
    rec.log("description", rr.TextDocument(
        "Frames a_T_b map b to a. Cameras use RDF (x right, y down, z forward); the board frame"
        " has z into the board. Timelines: 'stop' (robot stops), 'iteration' (LM)."),
        static=True)


@dataclass(frozen=True)
class Sink:
    """Where a recording goes.

    kind : "file" (``path``, written atomically), "spawn" (a new viewer), "connect" (a
        running viewer at ``url``, rerun's default when None), "serve" (a web viewer
        served from this process until Ctrl-C) or "stdout" (an .rrd stream to pipe)
    output : for "file", the :class:`~.outputs.Output` a command's plan reserved; the
        recording goes to its temporary and the plan publishes it with the run's other
        outputs (without one, the file is published alone when complete)
    """

    kind: str
    path: Path | None = None
    url: str | None = None
    output: object | None = None

    @classmethod
    def of(cls, target) -> Sink:
        """A Sink passes through; a path means a file."""
        return target if isinstance(target, Sink) else cls("file", Path(target))


def _write(rec, output, default_blueprint, log_fn):
    """Log into the temporary of a planned output (:class:`~.outputs.Output`); its plan
    publishes it.  rwhe writes the bytes, not rerun's file sink (io/recording_bytes.py)."""
    recording_bytes.to_output(rec, default_blueprint, log_fn, output)


def _emit(rec, target, default_blueprint, log_fn):
    sink = Sink.of(target)
    if sink.kind == "file":
        if sink.output is not None:
            _write(rec, sink.output, default_blueprint, log_fn)
            return

        with OutputPlan() as plan:
            _write(rec, plan.file("recording", sink.path), default_blueprint, log_fn)
            plan.publish()
        return
    if sink.kind == "spawn":
        rec.spawn(default_blueprint=default_blueprint)
    elif sink.kind == "connect":
        rec.connect_grpc(sink.url, default_blueprint=default_blueprint)
    elif sink.kind == "stdout":  # written by rwhe, as files are
        recording_bytes.to_stdout(rec, default_blueprint, log_fn)
        return
    elif sink.kind == "serve":
        rr = _rr()
        url = rec.serve_grpc(default_blueprint=default_blueprint)
        rr.serve_web_viewer(open_browser=False, connect_to=url)
        print(f"serving the recording at {url} (web viewer on http://localhost:9090);"
              " Ctrl-C to stop", file=sys.stderr)
    else:
        raise ValueError(f"unknown recording sink {sink.kind!r}")
    log_fn()
    rec.flush()
    if sink.kind == "serve":
        try:
            while True:
                time.sleep(1)
        except KeyboardInterrupt:
            pass


def _log_main(rec, rr, result, paths, images=True):
    """What every recording holds: static context, the scene of ``result``, the truth."""
    _log_static(rec, rr, result.problem, paths)
    log_scene(rec, rr, result, paths, images=images)
    log_truth(rec, rr, result, paths)


def _origin_covariance(covariance: np.ndarray, U: np.ndarray, inverted: bool) -> np.ndarray:
    """(3, 3) covariance of a frame's origin in its own coordinates, from the right-
    perturbation covariance of the unknown U that places it (parent_T_child = U, or U^-1).

    U Exp(xi) moves U's child origin by v (child coordinates); (U Exp(xi))^-1 =
    Exp(-xi) U^-1 moves U^-1's child origin t by [t]x w - v in parent coordinates.
    """
    if not inverted:
        return covariance[3:, 3:]
    t = -U[:3, :3].T @ U[:3, 3]
    J = np.hstack([np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]),
                   -np.eye(3)])
    parent = J @ covariance @ J.T
    return U[:3, :3] @ parent @ U[:3, :3].T


def log_uncertainty(rec, rr, result, paths: Paths):
    """3-sigma ellipsoids of the origins of the frames X and each Z_d place, and a text
    with 1-sigma per axis."""
    if result.covariance is None:
        return
    blocks = result.covariance.blocks
    for entity, _, name, block, U, inverted in viz_diagnostics.covariance_links(result, paths):
        sigmas, q = viz_diagnostics.ellipsoid(_origin_covariance(block, U, inverted))
        rec.log(f"{entity}/uncertainty", rr.Ellipsoids3D(
            half_sizes=[3 * sigmas], quaternions=[q], colors=[255, 200, 0],
            labels=[f"{name} 3-sigma"]), static=True)
    units = result.problem.units
    lines = ["1-sigma per axis (right perturbation): rotation deg about x y z, then"
             f" translation {units} along x y z", ""]
    for name in blocks:
        s = result.covariance.sigma(name)
        lines.append(f"{name}: rotation {np.round(np.degrees(s[:3]), 4).tolist()},"
                     f" translation {np.round(s[3:], 4).tolist()}")
    rec.log("uncertainty", rr.TextDocument("\n".join(lines)), static=True)


def log_outliers(rec, rr, result, paths: Paths):
    """Every stop's hand as a point (red where the stop or one of its images was flagged),
    and a text line per flag on the stop timeline."""
    mount = result.mount
    flagged_stops = set(result.outliers.stops)
    flagged_images = {int(i) for i, _ in result.outliers.images}
    chain = []
    frame = "hand"
    parents = {child: parent for parent, child in mount.scene_links}
    while frame in parents:
        chain.insert(0, (parents[frame], frame))
        frame = parents[frame]
    positions, colors = [], []
    for B in result.robot_poses():
        root_T_hand = np.eye(4)
        for link in chain:
            root_T_hand = root_T_hand @ mount.link_pose(link, result.X, None, B)
        positions.append(root_T_hand[:3, 3])
    for i in range(len(positions)):
        bad = i in flagged_stops or i in flagged_images
        colors.append([230, 40, 40] if bad else [60, 200, 90])
    rec.log(f"{paths.root}/robot_stops", rr.Points3D(
        positions, colors=colors, radii=2.0 * result.problem.board.scale / 25.0,
        labels=[f"stop {i}" for i in range(len(positions))]), static=True)
    for e in result.outliers.evidence:
        rec.set_time(STOP_TIMELINE, sequence=int(e.stop))
        where = f"stop {e.stop}" + (f" {e.camera}" if e.camera else "")
        rec.log("outliers", rr.TextLog(f"{where}: {e.test}: {e.statistic:.3g} >"
                                       f" {e.bound:.3g} ({e.meaning})", level="WARN"))


def log_online(rec, rr, history: list[dict]):
    """The online mode's updates (``OnlineCalibrator.history()``) on the stop timeline: a
    text line per stop (what it did or waits for), and once started the largest 1-sigma
    of each unknown (rotation deg, translation) and each translation of the unknowns."""
    for update in history:
        rec.set_time(STOP_TIMELINE, sequence=int(update["stop"]))
        rec.log("online/log", rr.TextLog(f"stop {update['stop']}: {update['message']}",
                                         level="INFO" if update["initialised"] else "DEBUG"))
        for name, values in update.get("sigma", {}).items():
            sigma = np.asarray(values)
            rec.log(f"online/sigma/{name}/rotation_deg", rr.Scalars(np.degrees(sigma[:3]).max()))
            rec.log(f"online/sigma/{name}/translation", rr.Scalars(sigma[3:].max()))
        for key, value in update.items():
            shape = np.shape(value) if key not in ("sigma", "intrinsics", "residuals") else ()
            if len(shape) < 2 or shape[-2:] != (4, 4):
                continue
            for d, matrix in enumerate(np.reshape(value, (-1, 4, 4))):
                entity = f"online/{key}" + (f"/{d}" if len(shape) == 3 else "")
                for axis, t in zip("xyz", matrix[:3, 3]):
                    rec.log(f"{entity}/t{axis}", rr.Scalars(float(t)))


def log_candidates(rec, rr, state, candidates, ranking, root: str = "suggest"):
    """Each candidate stop as the point where camera 0 (or the first camera that would see
    the board) would stand, in the board's frame, coloured by its gain alone (grey: sees
    nothing; dark to bright yellow), the picks labelled by their rank."""
    gains = np.asarray(ranking.first_gain, float)
    top = gains.max() if gains.size and gains.max() > 0 else 1.0
    rank_of = {k: r for r, k in enumerate(ranking.order)}
    positions, colors, labels = [], [], []
    for k, hand_T_base in enumerate(candidates):
        d = ranking.visible[k][0] if ranking.visible[k] else 0
        B = state.mount.robot_pose(np.asarray(hand_T_base, float))
        board_T_camera = invert(state.Zs[d] @ B @ invert(state.X))
        positions.append(board_T_camera[:3, 3])
        if not ranking.visible[k]:
            colors.append([120, 120, 120])
        else:
            level = gains[k] / top
            colors.append([int(60 + 195 * level), int(40 + 180 * level), 30])
        labels.append(f"candidate {k}" + (f": pick {rank_of[k] + 1}" if k in rank_of else "")
                      + f" (gain {gains[k]:.2f})")
    rec.log(f"{root}/candidates", rr.Points3D(
        positions, colors=colors, labels=labels,
        radii=[3.0 * state.board.scale / 25.0 if k in rank_of else 1.5 * state.board.scale
               / 25.0 for k in range(len(positions))]), static=True)
    rec.log(f"{root}/board", rr.Points3D(state.board.points, colors=[255, 255, 255],
                                          radii=0.5 * state.board.scale / 25.0), static=True)


def log_suggestion(state, candidates, ranking, target):
    """Record a ranking (``rwhe suggest --rerun``): the candidates and the board."""
    rr = _rr()
    rec = rr.RecordingStream(APP_ID + "-suggest")
    import rerun.blueprint as rrb

    _emit(rec, target, rrb.Blueprint(rrb.Spatial3DView(origin="suggest", name="candidates")),
          lambda: log_candidates(rec, rr, state, candidates, ranking))


def log_calibration(result, target, images: bool = True, online: list[dict] | None = None):
    """Record one calibration to ``target``: a path (an .rrd file) or a :class:`Sink`;
    ``online``: the online mode's updates (:func:`log_online`)."""
    rr, p = _rr(), result.problem
    paths, rec = Paths(p.mount), rr.RecordingStream(APP_ID)

    def log_all():
        _log_result(rec, rr, result, paths, images)
        if online:
            log_online(rec, rr, online)

    _emit(rec, target, blueprint(p.camera_names, p.mount), log_all)


def _log_result(rec, rr, result, paths, images):
    _log_main(rec, rr, result, paths, images)
    log_history(rec, rr, result, paths)
    log_rae(rec, rr, result)
    log_loop_errors(rec, rr, result)
    log_uncertainty(rec, rr, result, paths)
    log_outliers(rec, rr, result, paths)
    viz_diagnostics.log_diagnostics(rec, rr, result, paths)


def log_calibration_live(problem, target, run, images: bool = True):
    """Record an online calibration as it runs: ``run(log_update)`` replays the stops,
    calling ``log_update(update_document)`` after each (logged at once, :func:`log_online`:
    a viewer on ``target`` shows each stop as it arrives), and returns the final Result,
    whose scene is logged last.  Returns what ``run`` returned."""
    rr = _rr()
    paths, rec = Paths(problem.mount), rr.RecordingStream(APP_ID)
    out = {}

    def log_all():
        out["result"] = run(lambda update: log_online(rec, rr, [update]))
        _log_result(rec, rr, out["result"], paths, images)

    _emit(rec, target, blueprint(problem.camera_names, problem.mount), log_all)
    return out["result"]


def log_comparison(results, target):
    """Every method's frames under ``<root>/methods/<method>``; the first one in full."""
    rr, p = _rr(), results[0].problem
    paths, rec = Paths(p.mount), rr.RecordingStream(APP_ID)

    def log_all():
        _log_main(rec, rr, results[0], paths)
        for r in results:
            log_scene(rec, rr, r, paths, prefix=f"{paths.root}/methods/{r.method}/", images=False)
            log_history(rec, rr, r, paths, method=r.method)

    _emit(rec, target, blueprint(p.camera_names, p.mount), log_all)


def log_experiment(rows, target):
    """The Shah-protocol curves (mean error vs eta) as scalar series, one per method."""
    rr = _rr()
    rec = rr.RecordingStream(APP_ID + "-experiment")
    import rerun.blueprint as rrb

    stats = summary(rows)

    def log_all():
        for (dataset, method), s in stats.items():
            for k, eta in enumerate(s["eta"]):
                rec.set_time("eta_x1000", sequence=round(eta * 1000))
                for key in ("e_RX", "e_RZ", "e_tX", "e_tZ"):
                    rec.log(f"dataset_{dataset}/{key}/{method}", rr.Scalars(s[key][k]))

    views = [rrb.TimeSeriesView(origin=f"dataset_{d}/{k}", name=f"{d} {k}")
             for d in sorted({d for d, _ in stats}) for k in ("e_RX", "e_RZ", "e_tX", "e_tZ")]
    _emit(rec, target, rrb.Blueprint(rrb.Grid(*views)), log_all)


def log_validation(validation, target):
    """``rwhe validate --rerun``: per camera, every method's held-out RMS per stop against
    the one predicted, on the stop timeline (one plot per camera)."""
    rr = _rr()
    rec = rr.RecordingStream(APP_ID + "-validate")
    import rerun.blueprint as rrb

    names = validation.problem.camera_names

    def log_all():
        for method, score in validation.selection.scores.items():
            for h in sorted(score.held_out, key=lambda h: h.stop):
                rec.set_time(STOP_TIMELINE, sequence=h.stop)
                rec.log(f"validation/{h.camera}/{method}/observed", rr.Scalars(h.observed_px))
                if h.predicted_px is not None:
                    rec.log(f"validation/{h.camera}/{method}/predicted",
                            rr.Scalars(h.predicted_px))

    views = [rrb.TimeSeriesView(origin=f"validation/{n}", name=f"{n}: held-out RMS px")
             for n in names]
    _emit(rec, target, rrb.Blueprint(rrb.Grid(*views)), log_all)
