"""Frequency grids in Hz."""

from __future__ import annotations

import numpy as np

from designer.errors import SpecError

__all__ = ["log_grid", "densify"]


def log_grid(f_min_hz: float, f_max_hz: float, n: int) -> np.ndarray:
    """Logarithmic grid of ``n`` points from ``f_min_hz`` to ``f_max_hz`` inclusive [Hz].

    Parameters
    ----------
    f_min_hz, f_max_hz : float
        Ends of the grid [Hz].
    n : int
        Number of points.
    """
    if not (0 < f_min_hz < f_max_hz):
        raise SpecError(f"need 0 < f_min_hz < f_max_hz, got {f_min_hz}, {f_max_hz}")
    if n < 2:
        raise SpecError("a grid needs at least 2 points")
    return np.geomspace(f_min_hz, f_max_hz, int(n))


def densify(f_hz: np.ndarray, factor: int) -> np.ndarray:
    """Grid with ``factor`` times as many points, log-spaced between the same ends.

    Used to re-check every design bound on a grid ten times denser than the
    one it was designed on.

    Parameters
    ----------
    f_hz : array_like
        Increasing grid [Hz].
    factor : int
        Ratio of the new number of intervals to the old.
    """
    f = np.asarray(f_hz, float)
    if f.size < 2 or factor < 1:
        raise SpecError("densify needs >= 2 points and factor >= 1")
    return np.geomspace(f[0], f[-1], (f.size - 1) * int(factor) + 1)
