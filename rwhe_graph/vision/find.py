"""Finding the target in many images, over several processes.

Detection is OpenCV work on one image at a time (50-130 ms each on the bundled sets)
and independent across images, so a process pool divides the wall time by about
the number of cores (``benchmarks/detection.py``).  Each worker runs OpenCV with one
thread: the pool, not OpenCV, uses the cores.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2

from ..errors import CalibrationError
from ..io import images
from ..io.workers import Pool, default_jobs, worker_context
from ..model.checks import shown
from ..model.targets import Detection, Target

#: Below this many images a pool costs more than it saves.
MIN_IMAGES_FOR_POOL = 4


@dataclass(frozen=True)
class Found:
    """What one image holds.

    Attributes
    ----------
    detection : Detection or None - the target's points, None when it is not there
        (or when ``rejected`` says why they cannot be used)
    size : (width, height) - pixels
    rejected : str or None - why a detection cannot give a pose (Target.check)
    """

    detection: Detection | None
    size: tuple[int, int]
    rejected: str | None = None


def find_target(image_path: Path, target: Target) -> tuple[Detection | None, tuple[int, int]]:
    """The target's points found in one image (or None), and the image's (width, height)."""
    gray = images.read_gray(image_path)
    try:
        found = target.detect(gray)
    except cv2.error as exc:
        raise CalibrationError(f"{shown(image_path)}: the {target.describe()} detector failed"
                               f" on this image ({cv_message(exc)})") from None
    return found, (gray.shape[1], gray.shape[0])


def cv_message(exc: cv2.error) -> str:
    """OpenCV's one-line reason, without its source file and line."""
    text = str(exc).strip().splitlines()[-1] if str(exc).strip() else "OpenCV error"
    return text.split(") ", 1)[-1] if text.startswith("OpenCV(") else text


def find_in_image(target: Target, path: Path) -> Found:
    """The target in one image file, checked by the target's own rules."""
    detection, size = find_target(path, target)
    if detection is None:
        return Found(None, size)
    reason = target.check(detection)
    return Found(None, size, reason) if reason else Found(detection, size)


def find_in_images(target: Target, paths: list[Path], jobs: int | None = None,
                   progress=None) -> list[Found]:
    """:func:`find_in_image` for every path, in order, on ``jobs`` processes.

    Parameters
    ----------
    jobs : processes (None: :func:`default_jobs`; 1: in this process)
    progress : callable(done, total), optional - called as images finish
    """
    jobs = default_jobs() if jobs is None else max(1, int(jobs))
    total = len(paths)
    if jobs == 1 or total < MIN_IMAGES_FOR_POOL:
        found = []
        for k, path in enumerate(paths):
            found.append(find_in_image(target, path))
            if progress:
                progress(k + 1, total)
        return found
    results: list[Found | None] = [None] * total
    # OpenCV's thread pool does not survive a fork (a child that touches it waits for
    # threads that are not there), so it is stopped before the workers fork, who then
    # run OpenCV on one thread each, and restarted after.
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    context = worker_context(preload=["rwhe_graph.vision.find"])
    # A fork server's children start from a process that never ran OpenCV's pool.
    setup = {} if context.get_start_method() == "fork" else \
        {"initializer": cv2.setNumThreads, "initargs": (1,)}
    try:
        # A few images a task: one task costs ~1 ms of pickling and queueing, an image
        # 15-130 ms; small enough chunks keep both workers busy to the end.
        size = max(1, total // (8 * jobs))
        chunks = [list(range(k, min(k + size, total))) for k in range(0, total, size)]
        # A pool that cannot start its workers, or loses one, is one CalibrationError;
        # interrupted, its workers are stopped and the tasks not started dropped.
        with Pool(min(jobs, len(chunks)), context, "search the images", **setup) as pool:
            futures = pool.submit_all(_find_chunk, [(target, [paths[k] for k in chunk])
                                                    for chunk in chunks])
            done = 0
            for future in pool.completed(futures):
                chunk = chunks[futures[future]]
                for k, found in zip(chunk, future.result()):
                    results[k] = found
                done += len(chunk)
                if progress:
                    progress(done, total)
    finally:
        cv2.setNumThreads(threads)
    return results


def _find_chunk(target: Target, paths: list[Path]) -> list[Found]:
    return [find_in_image(target, path) for path in paths]


@dataclass
class Searched:
    """Every image of a problem that was searched: (camera, stop or None, path) -> Found."""

    keys: list[tuple[str, int | None, Path]]
    found: list[Found]

    def stops(self, camera: str):
        """(stop, path, Found) of the camera's stop images, in stop order."""
        return [(i, p, f) for (c, i, p), f in zip(self.keys, self.found)
                if c == camera and i is not None]

    def internal(self, camera: str):
        """(path, Found) of the camera's images for intrinsics only."""
        return [(p, f) for (c, i, p), f in zip(self.keys, self.found)
                if c == camera and i is None]

    def sizes(self, camera: str) -> dict[tuple[int, int], list[Path]]:
        """{(width, height): [paths]} of the camera's searched images."""
        out: dict[tuple[int, int], list[Path]] = {}
        for (c, _, p), f in zip(self.keys, self.found):
            if c == camera:
                out.setdefault(f.size, []).append(p)
        return out


def search_all(problem, observations, jobs=None, progress=None) -> Searched:
    """Search every image that still needs it (``observations``: per stop, {camera:
    Observation}), and every camera's internal images, in one pool."""
    keys = []
    for cam in problem.cameras:
        for i, seen in enumerate(observations):
            obs = seen.get(cam.name)
            if obs is not None and obs.image is not None and obs.corners is None \
                    and not obs.searched:
                keys.append((cam.name, i, Path(obs.image)))
        keys += [(cam.name, None, Path(p)) for p in problem.internal_images.get(cam.name, [])]
    return Searched(keys, find_in_images(problem.board, [p for *_, p in keys], jobs, progress))


def common_image_size(problem, camera, sizes: dict) -> tuple[int, int] | None:
    """The one size of a camera's images; CalibrationError naming the odd ones out when
    they differ (intrinsics hold for one size: calibrating on mixed sizes would give the
    size of the last image read and a wrong camera)."""
    stated = camera.image_size
    if stated is not None:
        stated = tuple(int(v) for v in stated)
    if not sizes:
        return stated
    common = max(sizes, key=lambda size: len(sizes[size]))
    odd = {size: paths for size, paths in sizes.items() if size != common}
    if stated is not None and stated != common:
        odd, common = sizes, stated
    if odd:
        listed = "; ".join(f"{len(paths)} at {w}x{h} ({Path(paths[0]).name}"
                           f"{', ...' if len(paths) > 1 else ''})"
                           for (w, h), paths in sorted(odd.items(), key=lambda kv: -len(kv[1])))
        raise CalibrationError(
            f"{problem.source}: camera {camera.name}: images differ in size: the camera's"
            f" size is {common[0]}x{common[1]} but {listed}; intrinsics hold for one size, so a"
            " camera's images must all have one size: remove or resize those images, or"
            " give them a camera of their own")
    return common
