"""The read model of a built map (covpath.coverage): columns and voxels read from their chunks."""

from __future__ import annotations

import numpy as np

from covpath.coverage import CoverageMap
from covpath.store import Store


def test_columns_and_voxels_from_chunks_are_the_volume(small_store: Store, small_map: CoverageMap) -> None:
    # a fresh map reads chunks (200 x 200 columns: 2 x 2 chunks of 128) with a cache of one chunk, so
    # points in random order that span every chunk are grouped chunk by chunk and each read once
    cold = small_store.open_map(small_map.map_id)
    cold.cache_bytes = 1
    sinr, serving = small_map.volume("mmw28")
    ny, nx, nz = sinr.shape
    rng = np.random.default_rng(3)
    ri, ci = rng.integers(0, ny, 500), rng.integers(0, nx, 500)
    k = rng.integers(0, nz, 500)
    s, v = cold.columns("mmw28", ri, ci)
    assert np.array_equal(s, sinr[ri, ci], equal_nan=True) and np.array_equal(v, serving[ri, ci])
    assert cold.loads == len(np.unique((ri // 128) * 2 + ci // 128)) == 4
    s, v = cold.voxels("mmw28", ri, ci, k)
    assert s.shape == v.shape == (500,)
    assert np.array_equal(s, sinr[ri, ci, k], equal_nan=True) and np.array_equal(v, serving[ri, ci, k])
    empty = cold.voxels("mmw28", ri[:0], ci[:0], k[:0])
    assert empty[0].shape == empty[1].shape == (0,)
