"""Vision: finding the target in images (:func:`find_target`), the board's pose from its
corners (:func:`solve_pnp`), and the detection stage of a calibration (:mod:`.detect`)."""

from .detect import solve_pnp
from .find import find_target

__all__ = ["find_target", "solve_pnp"]
