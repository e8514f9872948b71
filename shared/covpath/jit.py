"""Compile covpath's numba kernels ahead of use, so that every process loads them (``covpath warm-up``).

Numba compiles a kernel the first time a process calls it and keeps the machine code in its on-disk
cache (``__pycache__`` beside the source, or ``$NUMBA_CACHE_DIR``); later processes load it from there.
Compiling all of covpath's kernels took 62-71 s on the 2-core machine (5 runs). A process that
compiled a kernel also runs it more slowly than a process that loaded it: the SINR kernel
(``sinr_tile``) on the demo's central tile, 2 bands, took 0.59 s in the process that compiled it
and 0.475 s in the next process, which loaded the same code from the cache and gave the same bits
(bench/RESULTS.md). Why is not known. So on a fresh install the first build paid for the
compilation, and then ran slower in the worker that had compiled.

:func:`warm_up` runs every kernel of a build and of every planner on a small city, in a temporary
store. Afterwards the service's processes, the command line and the benchmarks load the kernels and do
not compile them. Numba compiles a kernel once per argument type, writability included, so the build's
raster inputs are always read-only C arrays (:func:`covpath._kernels.readonly`): otherwise a small city
whose chunks span its whole DSM passes read-only slices where other cities pass copies, and its first
build compiles its own variants of the SINR and far-field kernels (~20 s each) after the warm-up
(tests/core/test_jit.py builds such maps and checks that no kernel gains a signature).
``make``'s setup and the image build (deploy/Dockerfile) run it. The cache belongs to the CPU it was
compiled on: a process on another CPU compiles again, as it would without this step.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable


def warm_up(progress: Callable[[str], None] | None = None) -> dict[str, float]:
    """Compile (or load) every numba kernel: build a small map, plan a path with every planner on it and
    evaluate two pairs.

    The map: a 400 m demo city, 4 sites, the default bands, with near, far and coarse-tier cells (the
    horizons, SINR, far-field, block-maximum and encoding kernels). The plans and the evaluation cover
    the search, profile, chunk-reading and metrics kernels. Returns the seconds the build and the
    planning took. ``progress`` is told each step as it starts (the first run compiles for ~1 min)."""
    from covpath.bands import DEFAULT_BANDS
    from covpath.demo import demo_city
    from covpath.evaluation import evaluate
    from covpath.planners import PLANNERS
    from covpath.planning import plan
    from covpath.request import PlanRequest
    from covpath.store import Store
    from covpath.volume import FarField, MapSpec

    city = demo_city(400, 4)
    a = city.meta.area
    spec = MapSpec(city_id=city.city_id, bands=tuple(DEFAULT_BANDS.values()), area=a,
                   far_field=FarField(radius_m=50.0, min_near=1, coarse_radius_m=150.0))
    x0, y0 = city.grid_to_xy(a.col0 + 10, a.row0 + 10)
    x1, y1 = city.grid_to_xy(a.col1 - 10, a.row1 - 10)
    say = progress or (lambda _msg: None)
    with tempfile.TemporaryDirectory(prefix="covpath-warm-up-") as tmp:
        store = Store(tmp)
        t0 = time.perf_counter()
        say(f"map kernels: a {len(spec.bands)}-band map of a 400 m city (horizons, SINR, far field, encoder)")
        store.build_map(city, spec)
        t1 = time.perf_counter()
        cmap = store.open_map(spec.map_id)
        for name in PLANNERS:
            say(f"planner {name}")
            req = PlanRequest.parse({"band": spec.bands[0].id, "planner": name,
                                     "start": {"x": float(x0), "y": float(y0)},
                                     "goal": {"x": float(x1), "y": float(y1)}})
            plan(cmap, req)
        say("evaluation metrics")
        evaluate(cmap, n_pairs=2, bands=(spec.bands[0].id,), workers=1)
        t2 = time.perf_counter()
    return {"build_s": t1 - t0, "plans_s": t2 - t1}


__all__ = ["warm_up"]
