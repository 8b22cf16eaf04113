"""``rwhe compare``: every method on one dataset, as a table like the paper's Tables 2-9."""

from __future__ import annotations

import time

from ..errors import CalibrationError
from ..methods import METHODS
from ..model.problem import Problem
from ..pipeline import calibrate
from ..result import Result
from ..vision.detect import detect, needs_detection


def methods_for(problem: Problem, include_baselines: bool | None = None) -> list[str]:
    """The paper runs its comparison methods on one-camera datasets only; the kinematic
    method needs joint readings."""
    if include_baselines is None:
        include_baselines = len(problem.cameras) == 1
    return [name for name, m in METHODS.items()
            if (m.family != "comparison" or include_baselines)
            and (problem.has_joints or not m.needs_joints)]


def compare(problem: Problem, methods: list[str] | None = None, start: str = "closed-form",
            progress=None, record_history: bool = False) -> tuple[list[dict], list[Result]]:
    """Detect once, run each method; returns (rows, results). Failing methods get a row
    with their error instead of numbers, so one bad method does not hide the others."""
    t0 = time.perf_counter()
    if needs_detection(problem):
        problem, _ = detect(problem)
    detection_s = time.perf_counter() - t0
    methods = methods or methods_for(problem)
    has_corners = any(problem.corner_stops(c.name) for c in problem.cameras)
    rows, results = [], []
    for method in methods:
        if METHODS[method].needs_corners and not has_corners:
            continue
        if progress:
            progress(method)
        try:
            result = calibrate(problem, method, start=start, record_history=record_history)
        except CalibrationError as exc:
            rows.append({"method": method, "error": str(exc)})
            continue
        except (ArithmeticError, ValueError, RuntimeError, MemoryError) as exc:
            # A method's own failure (numpy, gtsam) must not hide the other methods' rows.
            rows.append({"method": method, "error": f"internal error ({type(exc).__name__}:"
                                                    f" {exc})"})
            continue
        results.append(result)
        rows.append(row_of(result))
    for row in rows:
        row["detection_s"] = detection_s
    return rows, results


def row_of(result: Result) -> dict:
    m = result.metrics
    row = {"method": result.method, "time_s": result.timing.solve, "e_R1": m.e_R1,
           "e_R2_deg": m.e_R2_deg, "e_t": m.e_t, "e_C": m.e_C, "rae": m.rae}
    for name, value in zip(result.problem.camera_names, m.rrmse_px):
        row[f"rmse_px_{name}"] = value
    gt = m.ground_truth
    if gt:
        if gt.X is not None:
            row["gt_X_deg"], row["gt_X_t"] = gt.X.angle_deg, gt.X.e_t
        for name, z in zip(result.problem.camera_names, gt.Z):
            if z is not None:
                row[f"gt_Z_{name}_deg"], row[f"gt_Z_{name}_t"] = z.angle_deg, z.e_t
    return row


def columns(rows: list[dict]) -> list[str]:
    cols = []
    for row in rows:
        cols += [k for k in row if k not in cols and k not in ("error", "detection_s")]
    return cols


def format_table(rows: list[dict]) -> str:
    cols = columns(rows)

    def cell(value):
        if value is None:
            return "-"
        if isinstance(value, float):
            return f"{value:.6g}"
        return str(value)

    table = [cols] + [[cell(r.get(c)) for c in cols] for r in rows if "error" not in r]
    widths = [max(len(line[i]) for line in table) for i in range(len(cols))]
    lines = ["  ".join(v.rjust(w) if i else v.ljust(w)
                       for i, (v, w) in enumerate(zip(line, widths))) for line in table]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines += [f"{r['method']}: failed: {r['error']}" for r in rows if "error" in r]
    return "\n".join(lines)


#: Columns the CSV adds after the table's own: why a method failed.
CSV_FIELDS_LAST = ["error"]
