"""The CustomFactor glue shared by the two-variable (X, Z) factors."""

from __future__ import annotations

import gtsam
import numpy as np


def pair_factor(noise, keys, read, residual_fn, *measurements) -> gtsam.CustomFactor:
    """A CustomFactor on two variables read as matrices by ``read(values, key)``.

    ``residual_fn(x, z, *measurements, jacobians=False)`` is the pure residual; with
    ``jacobians=True`` it also returns d/dx and d/dz, assigned into gtsam's H by index.
    """
    def error(this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        x, z = read(values, keys[0]), read(values, keys[1])
        if H is None:
            return residual_fn(x, z, *measurements)
        residual, d_x, d_z = residual_fn(x, z, *measurements, jacobians=True)
        H[0] = np.asfortranarray(d_x)
        H[1] = np.asfortranarray(d_z)
        return residual

    return gtsam.CustomFactor(noise, list(keys), error)
