"""``covpath warm-up`` (covpath/jit.py) compiles every numba kernel the product runs."""

import json
import subprocess
import sys

# In a new process (pytest's own has run other kernels already): after warm_up, every public kernel (the
# ones covpath calls from Python; private helpers are compiled into them) holds a compiled or loaded
# signature, save the float64 ray-marching reference of the tests and benchmarks.
PROBE = """
import json, numba
from covpath import _kernels, _path_kernels
from covpath.planners import _kernels as _planner_kernels
from covpath.jit import warm_up
t = warm_up()
missing = [f"{m.__name__}.{name}" for m in (_kernels, _path_kernels, _planner_kernels)
           for name, f in vars(m).items()
           if isinstance(f, numba.core.registry.CPUDispatcher) and f.__module__ == m.__name__
           and not name.startswith("_") and not f.signatures]
print(json.dumps({"times": t, "missing": missing}))
"""


def test_warm_up_compiles_every_kernel() -> None:
    r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["missing"] == ["covpath._kernels.horizon_raymarch"]
    assert out["times"]["build_s"] > 0 and out["times"]["plans_s"] > 0


def test_warm_up_command_prints_its_times() -> None:
    r = subprocess.run([sys.executable, "-m", "covpath.cli", "warm-up"], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("numba kernels ready: build ")
