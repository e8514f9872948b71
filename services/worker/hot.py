"""Hot maps: decoded band volumes kept in the worker process's memory, least recently used out.

Opening a map reads its city rasters; the first use of a band decodes its whole volume from zarr (a few
hundred MB for the demo city). Both stay here, so a repeat plan on a hot map touches no zarr. The bound
is on the bytes of decoded volumes (``COVPATH_WORKER_CACHE_BYTES``); the map used last is never evicted,
even when it alone exceeds the bound. Each process of a prefork worker has its own cache.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable

from covpath.store import CoverageMap, Store


class HotMaps:
    """A bounded LRU of :class:`~covpath.store.CoverageMap` by map id.

    ``on_load(kind)`` is called with ``"map"`` when a map is opened from the store and ``"volume"``
    when a band volume is decoded (the worker counts both in Redis).
    """

    def __init__(self, store: Store, max_bytes: int, on_load: Callable[[str], None] | None = None) -> None:
        self.store = store
        self.max_bytes = max_bytes
        self.on_load = on_load or (lambda kind: None)
        self._maps: OrderedDict[str, CoverageMap] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, map_id: str, band: str | None = None) -> CoverageMap:
        """The complete map ``map_id``, with ``band``'s volume decoded when given."""
        with self._lock:
            cmap = self._maps.get(map_id)
            if cmap is None:
                cmap = self.store.open_map(map_id)
                self.on_load("map")
                self._maps[map_id] = cmap
            self._maps.move_to_end(map_id)
            if band is not None:
                before = cmap.nbytes
                cmap.volume(band)
                if cmap.nbytes != before:
                    self.on_load("volume")
                    self._evict()
            return cmap

    def _evict(self) -> None:
        while len(self._maps) > 1 and self.nbytes > self.max_bytes:
            self._maps.popitem(last=False)

    @property
    def nbytes(self) -> int:
        """Bytes of decoded volumes held."""
        return sum(m.nbytes for m in self._maps.values())

    def __contains__(self, map_id: str) -> bool:
        return map_id in self._maps

    def __len__(self) -> int:
        return len(self._maps)
