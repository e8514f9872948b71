"""Debian files the tests need, unpacked from their packages under a temporary folder when the machine
lacks them (``apt-get download`` and ``dpkg -x``; CI has apt), installing nothing system-wide: PROJ's
EGM96 grid and libLLVM 19 (Sionna RT's CPU backend)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path


def unpack_deb(package: str, tmp: Path, wanted: str) -> Path | None:
    """The first file matching the glob ``wanted`` in Debian's ``package``, downloaded and unpacked
    under ``tmp`` unless it is already there; ``None`` where that does not work."""
    root = tmp / "x"
    found = sorted(root.glob(wanted))
    if not found and shutil.which("apt-get") and shutil.which("dpkg"):
        tmp.mkdir(parents=True, exist_ok=True)
        r = subprocess.run(["apt-get", "download", package], cwd=tmp, capture_output=True, text=True,
                           timeout=300)
        debs = list(tmp.glob(f"{package}_*.deb"))
        if r.returncode == 0 and debs:
            subprocess.run(["dpkg", "-x", str(debs[0]), str(root)], check=True, timeout=120)
        found = sorted(root.glob(wanted))
    return found[0] if found else None


def find_egm96(tmp: Path) -> str | None:
    """A folder holding PROJ's EGM96 grid (``egm96_15.gtx``, which PROJ itself reads, unlike the copy covpath
    ships): the installed one, or Debian's ``proj-data`` unpacked under ``tmp``; ``None`` where neither
    works."""
    from covpath import geoid

    found = geoid.available()
    if found is not None and found.name == geoid.GRID_NAME:  # PROJ's own, not the copy covpath ships
        return str(found.parent)
    grid = unpack_deb("proj-data", tmp, f"usr/share/proj/{geoid.GRID_NAME}")
    return str(grid.parent) if grid is not None else None


def find_llvm19(tmp: Path) -> str | None:
    """libLLVM >= 19 for Dr.Jit's CPU backend: the one :func:`covpath.raytrace.solve.llvm_library` finds,
    or Debian's ``libllvm19`` unpacked under ``tmp``; ``None`` where neither works."""
    from covpath.raytrace.solve import llvm_library

    found = llvm_library()
    if found is not None:
        return found
    lib = unpack_deb("libllvm19", tmp, "usr/lib/*/libLLVM.so.19.1")
    return str(lib) if lib is not None else None
