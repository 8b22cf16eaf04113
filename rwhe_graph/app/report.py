"""One self-contained HTML page of a calibration (``rwhe calibrate --report``).

The figures are matplotlib PNGs embedded as base64 ``data:`` URIs and the style is inline:
the page loads nothing, so it can be mailed, archived or opened offline.  matplotlib is
optional (``pip install 'rwhe-graph[plots]'``): it is imported only to draw, and
:func:`require_matplotlib` says what to install before any work.
"""

from __future__ import annotations

import base64
import html
import io
from dataclasses import dataclass

import numpy as np

from .. import __version__
from ..errors import CalibrationError
from ..model.frames import mount as mount_named

_STYLE = """
body { font-family: sans-serif; max-width: 72em; margin: 2em auto; padding: 0 1em;
       color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; }
table { border-collapse: collapse; margin: 0.5em 0; }
td, th { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: right; }
th { background: #f3f3f3; } td.text, th.text { text-align: left; }
pre { background: #f7f7f7; padding: 0.5em; overflow-x: auto; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { color: #555; font-size: 0.9em; }
.warn { color: #a40; } .chosen { font-weight: bold; }
"""


def require_matplotlib() -> None:
    """CalibrationError unless matplotlib can be imported (call it before any work)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise CalibrationError("--report draws its figures with matplotlib, which is not"
                               " installed: pip install 'rwhe-graph[plots]' (or matplotlib)"
                               ) from None


@dataclass(frozen=True)
class ReportFigure:
    """One figure of the page: its anchor, its caption and the PNG bytes."""

    key: str
    title: str
    png: bytes


def _canvas(rows: int = 1, cols: int = 1, size=(7.5, 3.2)):
    # matplotlib's object API, not pyplot: no global figure state, no GUI backend.
    from matplotlib.figure import Figure

    figure = Figure(figsize=(size[0], size[1] * rows), layout="constrained")
    return figure, figure.subplots(rows, cols, squeeze=False)


def _stops_axis(ax) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.set_xlabel("stop")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


def _png(figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=90, metadata={"Software": None})
    return buffer.getvalue()


def figures(result) -> list[ReportFigure]:
    """Every figure the page holds, in its order: reprojection RMS per stop, the robot
    pose corrections (joint, kinematic), and per camera the residual histogram and the
    board's coverage of the image (where there are corners)."""
    require_matplotlib()
    p = result.problem
    through_robot = result.reprojection_residuals()
    through_estimate = result.reprojection_residuals(estimated=True) \
        if result.estimated_robot_poses else [{} for _ in p.cameras]
    out = []
    if any(through_robot):
        out.append(ReportFigure("rms-per-stop", "Reprojection RMS per stop (px): through the"
                                " robot's poses (solid) and, where the method estimated"
                                " them, through its estimated poses (dashed)",
                                _rms_per_stop(p.camera_names, through_robot, through_estimate)))
    corrections = result.robot_corrections()
    if corrections:
        out.append(ReportFigure("robot-corrections", "Robot pose corrections per stop: how far"
                                f" {result.method} moved each stop's hand from "
                                + ("the calibrated kinematics" if result.robot is not None
                                   else "the reported pose") + " (rotation deg, translation"
                                f" {p.units})", _corrections(corrections, p.units)))
    flagged = {(int(i), c) for i, c in result.outliers.images} | \
        {(int(i), c) for i in result.outliers.stops for c in p.camera_names}
    for d, cam in enumerate(p.cameras):
        if not through_robot[d]:
            continue
        out.append(ReportFigure(f"histogram-{d}", f"Residuals of {cam.name}: distances between"
                                " detected and reprojected corners (px)",
                                _histogram(through_robot[d], through_estimate[d])))
        out.append(ReportFigure(f"coverage-{d}", f"Board coverage of {cam.name}: every detected"
                                " corner of every stop over the image (red: a flagged image"
                                " or stop)", _coverage(p, cam, flagged)))
    return out


def _rms_per_stop(names, through_robot, through_estimate) -> bytes:
    figure, axes = _canvas()
    ax = axes[0, 0]
    for d, name in enumerate(names):
        if not through_robot[d]:
            continue
        stops = sorted(through_robot[d])
        line, = ax.plot(stops, [np.sqrt(np.mean(through_robot[d][i] ** 2)) for i in stops],
                        "o-", label=f"{name}, robot's poses")
        if through_estimate[d]:
            stops = sorted(through_estimate[d])
            ax.plot(stops, [np.sqrt(np.mean(through_estimate[d][i] ** 2)) for i in stops],
                    "s--", color=line.get_color(), label=f"{name}, estimated poses")
    _stops_axis(ax)
    ax.set_ylabel("RMS (px)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    return _png(figure)


def _corrections(corrections, units: str) -> bytes:
    figure, axes = _canvas(1, 2)
    stops = list(corrections)
    axes[0, 0].bar(stops, [c.rotation_deg for c in corrections.values()], color="#4477aa")
    axes[0, 0].set_ylabel("rotation (deg)")
    axes[0, 1].bar(stops, [c.translation for c in corrections.values()], color="#cc6677")
    axes[0, 1].set_ylabel(f"translation ({units})")
    for ax in axes[0]:
        _stops_axis(ax)
        ax.grid(alpha=0.3, axis="y")
    return _png(figure)


def _histogram(through_robot: dict, through_estimate: dict) -> bytes:
    figure, axes = _canvas()
    ax = axes[0, 0]
    values = np.concatenate(list(through_robot.values()))
    top = max(float(np.percentile(values, 99.5)), 1e-6)
    bins = np.linspace(0.0, top, 40)
    ax.hist(np.clip(values, 0, top), bins=bins, color="#4477aa", alpha=0.7,
            label=f"robot's poses ({len(values)} corners)")
    if through_estimate:
        ax.hist(np.clip(np.concatenate(list(through_estimate.values())), 0, top), bins=bins,
                histtype="step", color="#cc3311", linewidth=1.5, label="estimated poses")
    ax.set_xlabel("residual (px; the last bin holds everything above it)")
    ax.set_ylabel("corners")
    ax.legend(fontsize="small")
    return _png(figure)


def _coverage(problem, camera, flagged) -> bytes:
    figure, axes = _canvas(size=(6.0, 4.5))
    ax = axes[0, 0]
    good, bad = [], []
    for i, stop in enumerate(problem.stops):
        obs = stop.observations.get(camera.name)
        if obs is not None and obs.corners is not None:
            (bad if (i, camera.name) in flagged else good).append(obs.corners)
    for corners, colour, label in ((good, "#4477aa", "detected corners"),
                                   (bad, "#dd2222", "flagged")):
        if corners:
            points = np.concatenate(corners)
            ax.scatter(points[:, 0], points[:, 1], s=3, color=colour, alpha=0.5, label=label)
    if camera.image_size is not None:
        width, height = camera.image_size
        ax.plot([0, width, width, 0, 0], [0, 0, height, height, 0], color="#333")
        ax.set_xlim(-0.02 * width, 1.02 * width)
        ax.set_ylim(1.02 * height, -0.02 * height)  # image rows grow downwards
    else:
        ax.invert_yaxis()
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    ax.legend(fontsize="small", loc="upper right")
    return _png(figure)


# -- the page -------------------------------------------------------------------------

def _e(value) -> str:
    return html.escape(str(value))


def _num(value, digits: int = 4) -> str:
    return "-" if value is None else f"{value:.{digits}g}"


def _table(header, rows, text_columns=1) -> str:
    def cell(tag, k, value):
        kind = ' class="text"' if k < text_columns else ""
        return f"<{tag}{kind}>{value}</{tag}>"

    head = "".join(cell("th", k, _e(h)) for k, h in enumerate(header))
    body = "".join("<tr>" + "".join(cell("td", k, v) for k, v in enumerate(row)) + "</tr>"
                   for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _frames_section(doc: dict) -> str:
    m = mount_named(doc["mount"])
    units = doc["units"]
    sigma = (doc.get("covariance") or {}).get("sigma", {})
    parts = []
    entries = [(f"{m.x_name} ({m.symbol(m.x_name)})", doc[m.x_name], "X")]
    entries += [(f"{m.z_name} ({m.symbol(m.z_name)}) {name}", z, f"Z{d}")
                for d, (name, z) in enumerate(zip(doc["cameras"], doc[m.z_name]))]
    for title, matrix, key in entries:
        text = "\n".join(" ".join(f"{v:14.6f}" for v in row) for row in matrix)
        parts.append(f"<h3>{_e(title)}</h3><pre>{_e(text)}</pre>")
        if key in sigma:
            s = np.asarray(sigma[key])
            parts.append("<p>1-sigma (right perturbation of the paper's symbol): rotation "
                         f"{_e(np.round(np.degrees(s[:3]), 5).tolist())} deg, translation "
                         f"{_e(np.round(s[3:], 5).tolist())} {_e(units)}</p>")
    cov = doc.get("covariance")
    if cov:
        parts.append(f"<p>Sigmas: {_e(cov.get('basis', ''))}; intrinsics"
                     f" {_e(cov.get('intrinsics', ''))}.</p>")
    else:
        parts.append("<p>No covariance was computed.</p>")
    rows = []
    for name, intr in zip(doc["cameras"], doc.get("intrinsics", [])):
        K = intr.get("K")
        rows.append([_e(name)] + ([_num(K[0][0], 6), _num(K[1][1], 6), _num(K[0][2], 6),
                                   _num(K[1][2], 6)] if K else ["-"] * 4)
                    + [_e(np.round(intr["dist"], 5).tolist()) if intr.get("dist") else "-"])
    parts.append("<h3>Intrinsics (px)</h3>" + _table(["camera", "fx", "fy", "cx", "cy",
                                                      "distortion"], rows))
    return "".join(parts)


def _metrics_section(doc: dict) -> str:
    met, units = doc["metrics"], doc["units"]
    estimated = met.get("rrmse_estimated_robot_px") or [None] * len(doc["cameras"])
    rows = [[_e(name), _num(value), _num(own)]
            for name, value, own in zip(doc["cameras"], met["rrmse_px"], estimated)]
    text = _table(["camera", "RMSE through the robot's poses (px)",
                   "through the estimated poses (px)"], rows)
    text += _table(["e_R2 (deg)", f"e_t ({units})", f"rae ({units})", "e_R1", "e_C"],
                   [[_num(met.get("e_R2_deg")), _num(met.get("e_t")), _num(met.get("rae")),
                     _num(met.get("e_R1")), _num(met.get("e_C"))]], text_columns=0)
    gt = met.get("ground_truth")
    if gt:
        rows = [["X", _num(gt["X"]["angle_deg"]), _num(gt["X"]["e_t"])]] if gt["X"] else []
        rows += [[f"Z{d}", _num(z["angle_deg"]), _num(z["e_t"])] for d, z in enumerate(gt["Z"])
                 if z]  # a part the ground truth does not know is left out
        text += "<h3>Against the ground truth</h3>" + _table(
            ["", "rotation (deg)", f"translation ({units})"], rows)
    noise = doc.get("noise")
    if noise:
        text += (f"<p>Noise ({'estimated' if noise.get('robot_estimated') else 'given'}): "
                 + ", ".join(f"{p:.3f} px" for p in noise["pixel_px"])
                 + f"; robot {noise['robot_rotation_deg']:.4f} deg,"
                 f" {noise['robot_translation']:.4f} {_e(units)} per axis.</p>")
    return text


def _outliers_section(doc: dict) -> str:
    out = doc.get("outliers") or {}
    parts = []
    if out.get("stops") or out.get("images"):
        verb = "dropped" if out.get("dropped") else "flagged"
        parts.append(f"<p>Outliers {verb}: stops {_e(out['stops'])}, images "
                     + _e(", ".join(f"{c} at stop {i}" for i, c in out["images"]) or "none")
                     + ".</p>")
        parts.append(_table(["stop", "camera", "test", "statistic", "bound", "meaning"],
                            [[_e(e["stop"]), _e(e.get("camera") or "-"), _e(e["test"]),
                              _num(e["statistic"]), _num(e["bound"]), _e(e["meaning"])]
                             for e in out.get("evidence", [])], text_columns=3))
    else:
        parts.append("<p>No stop or image was flagged.</p>")
    for key in ("warning", "note"):
        if out.get(key):
            parts.append(f"<p>{_e(out[key])}</p>")
    warnings = doc.get("warnings") or []
    parts.append("<h3>Warnings</h3>" + ("<ul>" + "".join(f'<li class="warn">{_e(w)}</li>'
                                                          for w in warnings) + "</ul>"
                                         if warnings else "<p>None.</p>"))
    return "".join(parts)


def _selection_section(doc: dict) -> str:
    chosen = doc.get("selection")
    if not chosen:
        return ""
    rows = []
    for method, c in chosen["candidates"].items():
        mark = ' class="chosen"' if method == chosen["method"] else ""
        rows.append([f"<span{mark}>{_e(method)}</span>",
                     _e(", ".join(_num(v) for v in c.get("rms_px") or [])),
                     _e(", ".join(_num(v) for v in c.get("predicted_rms_px") or [])),
                     _num(c.get("total_rms_px")), _num(c.get("median_observed_over_predicted")),
                     _e(c.get("failed", ""))])
    return (f"<h2 id=\"selection\">How auto chose</h2><p>{_e(chosen['reason'])}"
            f" ({_e(chosen['by'])}; {_e(chosen['rule'])}).</p>"
            + _table(["method", "held-out RMS per camera (px)", "predicted (px)", "total (px)",
                      "observed / predicted", "failed"], rows))


def _systematic_section(doc: dict) -> str:
    test = doc.get("systematic")
    if not test:
        return ""
    rows = [[_e(axis), _num(r2, 3), _num(test["p"][axis], 2),
             _num(np.degrees(test["structured_rms"][axis]) if axis.startswith("rotation")
                  else test["structured_rms"][axis])]
            for axis, r2 in test["leave_one_out_r2"].items()]
    verdict = "systematic: it follows the arm's configuration" if test["systematic"] else \
        "not shown to be systematic"
    return (f"<h2 id=\"systematic\">Is the robot's error systematic?</h2><p>{test['stops']}"
            f" stops tested: {_e(verdict)}. {_e(test['meaning'])}.</p>"
            + _table(["axis (hand frame)", "leave-one-out R^2", "p",
                      f"predicted part RMS (deg / {doc['units']})"], rows))


def report_html(result, title: str | None = None) -> str:
    """The page: the result (frames, sigmas, intrinsics), the metrics, the figures of
    :func:`figures`, outliers and warnings, auto's choice and the systematic test."""
    doc = result.to_json()
    shown = figures(result)
    p = result.problem
    title = title or f"rwhe-graph calibration of {p.source or 'a dataset'}"
    contents = "".join(f'<li><a href="#fig-{f.key}">{_e(f.title.split(":")[0])}</a></li>'
                       for f in shown)
    images = "".join(
        f'<figure id="fig-{f.key}"><img alt="{_e(f.title)}" src="data:image/png;base64,'
        f'{base64.b64encode(f.png).decode("ascii")}"><figcaption>{_e(f.title)}</figcaption>'
        "</figure>" for f in shown) or "<p>No corners: no image figures.</p>"
    start = f", start {doc['start']}" if doc.get("start") else ""
    t = doc["timing_s"]
    optimizer = doc["optimizer"]
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{_e(title)}</title><style>{_STYLE}</style></head><body>"
            f"<h1>{_e(title)}</h1>"
            f"<p>Method <b>{_e(doc['method'])}</b> ({_e(doc['mount'])}{_e(start)}), units"
            f" {_e(doc['units'])}, {len(p.stops)} stops, cameras"
            f" {_e(', '.join(doc['cameras']))}. Written by rwhe-graph {_e(__version__)}.</p>"
            f"<nav><h2>Figures</h2><ol>{contents}</ol></nav>"
            f"<h2 id=\"result\">Result</h2>{_frames_section(doc)}"
            f"<h2 id=\"metrics\">Metrics</h2>{_metrics_section(doc)}"
            f"<h2 id=\"figures\">Figures</h2>{images}"
            f"<h2 id=\"outliers\">Outliers and warnings</h2>{_outliers_section(doc)}"
            f"{_selection_section(doc)}{_systematic_section(doc)}"
            f"<h2 id=\"run\">Run</h2><p>Optimiser: {optimizer['iterations']} iterations, final"
            f" error {_num(optimizer.get('final_error'))}. Time: detection"
            f" {t['detection']:.3f} s, solve {t['solve']:.3f} s, total {t['total']:.3f} s.</p>"
            "</body></html>\n")


__all__ = ["ReportFigure", "figures", "report_html", "require_matplotlib"]
