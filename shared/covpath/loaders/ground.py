"""Estimating the bare terrain under a DSM when no DTM is given.

:func:`estimate_ground` is a morphological filter on 1 m pixels (grey opening, bare-ground test, nearest
ground pixel, smoothing; its docstring gives the method, the measured error and the limits) and
:func:`ground_method` the ``ground_source`` a city records for it. Input errors are
:class:`~covpath.errors.InvalidInput` (``field`` ``"dsm"`` or ``"window_m"``). Pure numpy/scipy: this
module imports none of the other loader modules.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from covpath.errors import InvalidInput

GROUND_TOL_M = 0.5
""":func:`estimate_ground`: a pixel at most this far above the DSM's opening is taken as bare ground."""

_FILL_SMOOTH_M = 31
""":func:`estimate_ground`: size of the box filter smoothing the ground interpolated under buildings."""

_BORDER_SWITCH_M = 5.0
""":func:`estimate_ground`: the two border treatments of the opening differing by more than this means a
building cut by the map's edge survived one of them (see :func:`_opening`)."""


def ground_method(window_m: int = 151) -> str:
    """The ``ground_source`` recorded for :func:`estimate_ground` with this window."""
    return f"estimated:opening-{int(window_m)}m"


def estimate_ground(dsm: np.ndarray, *, window_m: int = 151) -> np.ndarray:
    """Estimate the bare terrain under a DSM (1 m pixels).

    Method (a morphological filter, all with ``scipy.ndimage``):

    1. Grey **opening** of the DSM with a flat ``window_m`` x ``window_m`` square (minimum filter then
       maximum filter). It removes every object narrower than the window (buildings, trees) and keeps
       planar terrain exactly, slopes included. At the map's border the window is handled two ways:
       replicating the edge (exact on slopes, but a building cut by a corner of the map survives) and
       using only windows wholly inside the map (never keeps a building, biased low on slopes near the
       edge); the first is used unless it is more than 5 m above the second.
    2. Pixels at most :data:`GROUND_TOL_M` (0.5 m) above the opening are **bare ground** and keep their
       DSM height.
    3. The other pixels (buildings, vegetation, cars) take the height of the nearest ground pixel
       (Euclidean distance transform), smoothed by a 31 m box filter to remove the Voronoi steps.
    4. The result is clipped to be nowhere above the DSM.

    Measured error (``|estimate - true terrain|``, 1500 m x 1500 m synthetic cities, 0.3 s on one core):

    - terrain with a 1 % / 0.5 % slope plus a +-2 m undulation, one box 20-80 m wide and 10-40 m tall
      per 100 m cell (25 % built, the case in ``tests/core/test_loaders_ground.py``): median 0.00 m, 95th
      percentile 0.06 m (0.10 m under buildings), 99th 0.12 m, max 0.5 m;
    - a harsher case, a 2 % slope plus +-8 m hills (slopes up to 6 %), perimeter blocks of 60-120 m
      with courtyards and 12 m streets (54 % built): median 0.00 m, 95th percentile 0.43 m (0.56 m under
      buildings), 99th 1.2 m, max 3.6 m (near the map's corners, where no window sees beyond the edge).

    Limits: a building or connected roof wider than the window in both directions is taken as ground
    (raise ``window_m``); large low areas (water, quarries) pull the estimate down around them; the
    estimate knows nothing of bridges or tunnels.

    Parameters
    ----------
    dsm
        2D surface heights (m), finite.
    window_m
        Side of the opening's window in pixels (= metres), larger than the widest building; made odd and
        at most the DSM's size.

    Returns
    -------
    numpy.ndarray
        float32 ground heights of the DSM's shape, ``<= dsm`` everywhere.

    Raises
    ------
    InvalidInput
        ``field="dsm"`` for a non-2D, empty or non-finite array; ``field="window_m"`` below 3.
    """
    arr = np.asarray(dsm, dtype=np.float32)
    if arr.ndim != 2 or arr.size == 0:
        raise InvalidInput(f"must be a non-empty 2D array, got shape {arr.shape}", "dsm")
    if not np.isfinite(arr).all():
        raise InvalidInput("contains NaN or infinite values; fill its holes first", "dsm")
    if int(window_m) < 3:
        raise InvalidInput(f"must be at least 3, got {window_m}", "window_m")
    size = tuple(_odd_at_most(int(window_m), n) for n in arr.shape)
    opened = _opening(arr, size)
    is_ground = (arr - opened) <= GROUND_TOL_M
    # The global minimum of the DSM is always ground (the opening equals it there), so is_ground is never
    # empty and every pixel has a nearest ground pixel.
    idx = ndimage.distance_transform_edt(~is_ground, return_distances=False, return_indices=True)
    nearest = arr[idx[0], idx[1]]
    smooth = ndimage.uniform_filter(nearest, size=min(_FILL_SMOOTH_M, *arr.shape), mode="nearest")
    ground = np.where(is_ground, arr, smooth)
    return np.minimum(ground, arr).astype(np.float32)


def _odd_at_most(w: int, n: int) -> int:
    w = min(w, n)
    return w if w % 2 == 1 else max(w - 1, 1)


def _opening(arr: np.ndarray, size: tuple[int, ...]) -> np.ndarray:
    """Grey opening with the two border treatments of :func:`estimate_ground` combined."""
    low = ndimage.minimum_filter(arr, size=size, mode="nearest")
    replicated = ndimage.maximum_filter(low, size=size, mode="nearest")
    # Only windows wholly inside the map: invalidate the centres closer than half a window to an edge.
    inside_low = low.copy()
    for axis, w in enumerate(size):
        r = w // 2
        if r:
            head = [slice(None)] * arr.ndim
            tail = [slice(None)] * arr.ndim
            head[axis], tail[axis] = slice(0, r), slice(arr.shape[axis] - r, None)
            inside_low[tuple(head)] = -np.inf
            inside_low[tuple(tail)] = -np.inf
    inside = ndimage.maximum_filter(inside_low, size=size, mode="nearest")
    return np.where(replicated - inside > _BORDER_SWITCH_M, inside, replicated)
