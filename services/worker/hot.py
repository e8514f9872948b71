"""Hot maps: open maps and their decoded chunks kept in the worker process's memory, least recently used out.

Opening a map reads its city rasters; a plan, point or corridor then decodes only the chunks it touches
(:class:`~covpath.coverage.CoverageMap`), which stay in the map's chunk cache, so a repeat plan on a hot map
touches no zarr. The bound is on the bytes of decoded chunks of all maps together
(``COVPATH_WORKER_CACHE_BYTES``): each map's cache is bounded by it, and least recently used maps are
closed while the total exceeds it (the map used last stays). Each process of a prefork worker has its own
cache.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable

from covpath.coverage import CoverageMap
from covpath.store import Store


class HotMaps:
    """A bounded LRU of :class:`~covpath.coverage.CoverageMap` by map id.

    ``on_load(kind)`` is called with ``"map"`` when a map is opened from the store and with ``"chunk"``
    when one of its chunks is decoded (the worker counts both in Redis).
    """

    def __init__(self, store: Store, max_bytes: int, on_load: Callable[[str], None] | None = None) -> None:
        self.store = store
        self.max_bytes = max_bytes
        self.on_load = on_load or (lambda kind: None)
        self._maps: OrderedDict[str, CoverageMap] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, map_id: str, band: str | None = None) -> CoverageMap:
        """The complete map ``map_id`` (``band``: checked to exist on it)."""
        with self._lock:
            cmap = self._maps.get(map_id)
            if cmap is None:
                cmap = self.store.open_map(map_id)
                cmap.cache_bytes = self.max_bytes
                cmap.on_load = self._chunk_loaded
                self.on_load("map")
                self._maps[map_id] = cmap
            self._maps.move_to_end(map_id)
            self._evict()
            if band is not None:
                cmap.columns(band, [], [])  # NotFound for a band the map lacks
            return cmap

    def _chunk_loaded(self) -> None:
        self.on_load("chunk")
        with self._lock:
            self._evict()

    def _evict(self) -> None:
        while len(self._maps) > 1 and self.nbytes > self.max_bytes:
            self._maps.popitem(last=False)

    @property
    def nbytes(self) -> int:
        """Bytes of decoded chunks held."""
        return sum(m.nbytes for m in self._maps.values())

    def __contains__(self, map_id: str) -> bool:
        return map_id in self._maps

    def __len__(self) -> int:
        return len(self._maps)
