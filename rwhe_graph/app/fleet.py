"""``rwhe calibrate-many``: every dataset folder under one folder (a fleet of robot cells).

Each dataset is one independent job (:func:`calibrate_one`), calibrated as ``rwhe
calibrate`` would; the jobs run on Dask or a process pool (:mod:`rwhe_graph.app.jobs`) and
come back in the order of the folders' names.  A job returns the result's JSON text and
its summary row; the command writes every file itself, through one output plan, so a
worker never writes anything and a remote cluster needs only to read the datasets.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import CalibrationError
from ..io.readers import input_paths, load_dataset
from ..io.writers import json_text
from ..model.checks import shown
from ..pipeline import calibrate
from .jobs import error_line

#: summary.csv's columns before the per-camera ``rrmse_px_<k>`` (k = camera index).
SUMMARY_FIELDS = ("dataset", "status", "error", "method", "cameras", "stops", "e_R2_deg", "e_t",
                  "time_s")


def dataset_folders(root, exclude=()) -> list[Path]:
    """The folders directly under ``root`` (hidden ones and ``exclude`` left out), by name.

    Raises
    ------
    CalibrationError : ``root`` is not a folder, or holds no folder
    """
    root = Path(root)
    if not root.is_dir():
        what = "does not exist" if not os.path.lexists(root) else "is not a folder"
        raise CalibrationError(f"{shown(root)}: {what}; give the folder that holds one dataset"
                               " folder per robot cell")
    skip = {Path(os.path.realpath(p)) for p in exclude}
    folders = sorted((p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")
                      and Path(os.path.realpath(p)) not in skip), key=lambda p: os.fsencode(p.name))
    if not folders:
        raise CalibrationError(f"{shown(root)}: holds no dataset folder; give the folder that"
                               " holds one dataset folder per robot cell")
    return folders


@dataclass(frozen=True)
class DatasetJob:
    """What :func:`calibrate_one` needs: the folder and ``rwhe calibrate``'s options."""

    name: str
    folder: str
    method: str | None = None
    options: dict = field(default_factory=dict)
    start: str = "closed-form"
    weights: bool = True
    distortion: str = "k1k2p1p2"
    mount: str | None = None
    allow_outside: bool = False
    detect_jobs: int | None = 1


def calibrate_one(job: DatasetJob) -> dict:
    """Load and calibrate one dataset; never raises for the dataset's own faults.

    Returns
    -------
    dict : ``status`` "ok" or "error", ``error`` (one line or ""), ``row`` (the summary
        row), ``document`` (result.json's text, or None), ``inputs`` (the files the run
        read, for the output plan), ``warnings`` (library warnings, one line each)
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            problem = load_dataset(job.folder, allow_outside=job.allow_outside,
                                   mount=job.mount)
            result = calibrate(problem, job.method, start=job.start, weights=job.weights,
                               distortion=job.distortion, jobs=job.detect_jobs, **job.options)
            doc = result.to_json()
            text = json_text(doc)
        except CalibrationError as exc:
            error = error_line(exc)
        except Exception as exc:  # the others go on; the summary says what happened
            error = f"internal error ({error_line(exc)})"
        else:
            error = ""
    lines = [f"{w.category.__name__}: {w.message} ({w.filename}:{w.lineno})" for w in caught]
    if error:
        return {"status": "error", "error": error, "row": error_row(job, error),
                "document": None, "inputs": [], "warnings": lines}
    files, _dirs = input_paths(job.folder, problem)
    met = doc["metrics"]
    row = {"dataset": job.name, "status": "ok", "error": "", "method": doc["method"],
           "cameras": list(doc["cameras"]), "stops": len(problem.stops),
           "rrmse_px": list(met["rrmse_px"]), "e_R2_deg": met["e_R2_deg"], "e_t": met["e_t"],
           "time_s": doc["timing_s"]["total"]}
    return {"status": "ok", "error": "", "row": row, "document": text,
            "inputs": sorted(str(p) for p in files), "warnings": lines}


def error_row(job: DatasetJob, error: str) -> dict:
    return {"dataset": job.name, "status": "error", "error": error,
            "method": job.method or "auto", "cameras": [], "stops": None, "rrmse_px": [],
            "e_R2_deg": None, "e_t": None, "time_s": None}


def csv_rows(rows: list[dict]) -> tuple[list[dict], list[str]]:
    """summary.csv's rows and columns: lists flattened (cameras joined by spaces, one
    ``rrmse_px_<k>`` column per camera index), then ``result`` (the file, relative to OUT)."""
    n = max((len(r["rrmse_px"]) for r in rows), default=0)
    flat = []
    for r in rows:
        out = {k: r[k] for k in SUMMARY_FIELDS}
        out["cameras"] = " ".join(r["cameras"])
        out.update({f"rrmse_px_{k}": v for k, v in enumerate(r["rrmse_px"])})
        out["result"] = r.get("result") or ""
        flat.append(out)
    return flat, [*SUMMARY_FIELDS, *(f"rrmse_px_{k}" for k in range(n)), "result"]


def format_table(rows: list[dict]) -> str:
    """The summary printed by the command: one line per dataset."""
    width = max(7, *(len(r["dataset"]) for r in rows))
    lines = [f"{'dataset':{width}s}  status  {'method':14s} {'rrmse px':>14s} {'e_R2 deg':>9s}"
             f" {'e_t':>9s} {'time s':>7s}"]
    for r in rows:
        if r["status"] != "ok":
            lines.append(f"{r['dataset']:{width}s}  error   {r['error']}")
            continue
        rmse = "/".join("-" if v is None else f"{v:.3g}" for v in r["rrmse_px"]) or "-"
        lines.append(f"{r['dataset']:{width}s}  ok      {r['method']:14s} {rmse:>14s}"
                     f" {r['e_R2_deg']:9.3g} {r['e_t']:9.3g} {r['time_s']:7.2f}")
    return "\n".join(lines)


__all__ = ["SUMMARY_FIELDS", "DatasetJob", "calibrate_one", "csv_rows", "dataset_folders",
           "error_row", "format_table"]
