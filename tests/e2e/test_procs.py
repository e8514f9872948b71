"""services/procs.py: how the service's processes are started."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from services.procs import Proc


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity"), reason="CPU affinity is Linux's")
def test_a_pinned_process_and_its_children_run_on_their_cpu_only(tmp_path: Path) -> None:
    cpu = max(os.sched_getaffinity(0))
    code = ("import os, subprocess, sys; print(sorted(os.sched_getaffinity(0))); sys.stdout.flush(); "
            "subprocess.run([sys.executable, '-c', 'import os; print(sorted(os.sched_getaffinity(0)))'])")
    log = tmp_path / "p.log"
    p = Proc("pinned", [sys.executable, "-c", code], log=log, cpus=frozenset({cpu}))
    p.p.wait(30)
    p.stop()
    assert log.read_text().split() == [f"[{cpu}]", f"[{cpu}]"]
    free = tmp_path / "free.log"
    q = Proc("free", [sys.executable, "-c", "import os; print(len(os.sched_getaffinity(0)))"], log=free)
    q.p.wait(30)
    q.stop()
    assert int(free.read_text()) == len(os.sched_getaffinity(0))
