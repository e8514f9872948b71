"""``covpath warm-up`` (covpath/jit.py) compiles every numba kernel the product runs."""

import json
import subprocess
import sys

import pytest

# In a new process (pytest's own has run other kernels already), one probe for both tests below:
# - after warm_up, every public kernel (the ones covpath calls from Python; private helpers are compiled
#   into them) holds a compiled or loaded signature, save the float64 ray-marching reference of the tests
#   and benchmarks ("missing");
# - then maps unlike the warm-up's own and plans on them give no kernel a new signature: they run what
#   warm_up compiled instead of compiling another variant ("new"). A city 120 m wide: every 128-column
#   chunk spans its whole DSM, so the rasters' slices are read-only views (elsewhere they are copies),
#   with near and far cells; and 2 m voxel columns, whose rasters are pooled copies.
PROBE = """
import json, numba
from covpath import _kernels, _path_kernels
from covpath.planners import _kernels as _planner_kernels
from covpath.jit import warm_up
t = warm_up()
kernels = {f"{m.__name__}.{name}": (m, name, f) for m in (_kernels, _path_kernels, _planner_kernels)
           for name, f in vars(m).items() if isinstance(f, numba.core.registry.CPUDispatcher)}
missing = [k for k, (m, name, f) in kernels.items()
           if f.__module__ == m.__name__ and not name.startswith("_") and not f.signatures]
before = {k: len(f.signatures) for k, (_, _, f) in kernels.items()}
import tempfile
from covpath.bands import DEFAULT_BANDS
from covpath.city import Area, City, Site
from covpath.demo import demo_city
from covpath.planning import plan
from covpath.request import PlanRequest
from covpath.store import Store
from covpath.volume import FarField, MapSpec
demo = demo_city(400, 4)
rows, cols = 400, 120
xy = [demo.grid_to_xy(c, r) for c, r in ((30, 30), (90, 370))]
sites = tuple(Site(id=f"s{k}", x=float(x), y=float(y), height_agl=25.0) for k, (x, y) in enumerate(xy))
whole = Area(row0=0, row1=rows, col0=0, col1=cols)
meta = demo.meta.model_copy(update={"name": "strip", "shape": (rows, cols), "area": whole, "sites": sites})
city = City(meta, demo.dsm[:rows, :cols].copy(), demo.ground[:rows, :cols].copy())
with tempfile.TemporaryDirectory() as tmp:
    store = Store(tmp)
    store.put_city(city)
    for res in (1, 2):
        spec = MapSpec(city_id=city.city_id, bands=tuple(DEFAULT_BANDS.values()), area=whole,
                       resolution_m=res, far_field=FarField(radius_m=50.0, min_near=1))
        store.build_map(city, spec)
        x0, y0 = city.grid_to_xy(20, 20)
        x1, y1 = city.grid_to_xy(cols - 20, rows - 20)
        for name in ("caastar", "caa3d"):
            req = PlanRequest.parse({"band": "nr3500", "planner": name,
                                     "start": {"x": float(x0), "y": float(y0)},
                                     "goal": {"x": float(x1), "y": float(y1)}})
            plan(store.open_map(spec.map_id), req)
new = {k: [before[k], len(f.signatures)] for k, (_, _, f) in kernels.items()
       if len(f.signatures) != before[k]}
print(json.dumps({"times": t, "missing": missing, "new": new}))
"""


@pytest.fixture(scope="module")
def probe() -> dict:
    r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_warm_up_compiles_every_kernel(probe: dict) -> None:
    assert probe["missing"] == ["covpath._kernels.horizon_raymarch"]
    assert probe["times"]["build_s"] > 0 and probe["times"]["plans_s"] > 0


def test_maps_unlike_the_warm_ups_compile_nothing_more(probe: dict) -> None:
    assert probe["new"] == {}


def test_warm_up_command_prints_its_times() -> None:
    r = subprocess.run([sys.executable, "-m", "covpath.cli", "warm-up"], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("compiling covpath's numba kernels") and lines[-1].startswith(
        "numba kernels ready: build ")
    assert any("planner caa3d" in line for line in lines) and any("map kernels" in line for line in lines)
