"""Finding PROJ's EGM96 grid for the tests (core and end-to-end), installing nothing system-wide."""

from __future__ import annotations

from pathlib import Path


def find_egm96(tmp: Path) -> str | None:
    """A folder holding PROJ's EGM96 grid (``egm96_15.gtx``): the installed one, or Debian's ``proj-data``
    package unpacked under ``tmp`` (``apt-get download``; CI has apt); ``None`` where neither works."""
    import shutil
    import subprocess

    from covpath import geoid

    found = geoid.available()
    if found is not None:
        return str(found.parent)
    grid = tmp / "x" / "usr" / "share" / "proj" / geoid.GRID_NAME
    if not grid.is_file() and shutil.which("apt-get") and shutil.which("dpkg"):
        tmp.mkdir(parents=True, exist_ok=True)
        r = subprocess.run(["apt-get", "download", "proj-data"], cwd=tmp, capture_output=True, text=True,
                           timeout=300)
        debs = list(tmp.glob("proj-data_*.deb"))
        if r.returncode == 0 and debs:
            subprocess.run(["dpkg", "-x", str(debs[0]), str(tmp / "x")], check=True, timeout=120)
    return str(grid.parent) if grid.is_file() else None
