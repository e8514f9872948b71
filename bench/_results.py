"""What every benchmark shares: the machine line and the writer of its section of bench/RESULTS.md."""

from __future__ import annotations

import os
import platform
import subprocess
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"


def _cpu() -> str:
    """The CPU's model name (lscpu)."""
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


def machine() -> str:
    """Cores, CPU model, Python, date and time, and the load average (the machine may be shared)."""
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    return (f"nproc {os.cpu_count()}, {_cpu()}, Python {platform.python_version()}, "
            f"{time.strftime('%Y-%m-%d %H:%M')}, load average at start {load}")


def run_label() -> str:
    """A run's label in a history table: date, time and the CPU's first two words (``2026-12-18 09:10,
    AMD EPYC``)."""
    return f"{time.strftime('%Y-%m-%d %H:%M')}, {' '.join(_cpu().split()[:2])}"


EARLIER = "### Earlier runs"
"""The heading of a section's own history: a benchmark that rewrites its section keeps everything from
this heading to the section's end (notes written there by hand included) and adds its run's row to the
first table there."""


def write_section(section: str, body: str, history: tuple[str, str] | None = None) -> None:
    """Replace (or append) the level-2 section headed ``section`` of bench/RESULTS.md with ``body``.

    The section's :data:`EARLIER` block is kept below the new body. ``history``: ``(header, row)``, the
    Markdown header (its two lines) and this run's row of that block's table: the row goes first in the
    table, which is started with ``header`` when the block has none."""
    text = RESULTS.read_text() if RESULTS.exists() else "# Benchmark results\n"
    head, tail, kept = text.rstrip() + "\n\n", "", ""
    if section in text:
        head, rest = text.split(section, 1)
        nxt = rest.find("\n## ")
        tail = rest[nxt:] if nxt >= 0 else ""
        old = rest[:nxt] if nxt >= 0 else rest
        if EARLIER in old:
            kept = EARLIER + old.split(EARLIER, 1)[1].rstrip("\n")
    if history is not None:
        kept = _add_row(kept, *history)
    block = section + "\n\n" + body.strip("\n") + "\n" + ("\n" + kept + "\n" if kept else "")
    RESULTS.write_text(head + block + tail)


def _add_row(kept: str, header: str, row: str) -> str:
    """``kept`` (an :data:`EARLIER` block, or empty) with ``row`` first in its first table."""
    lines = kept.splitlines() if kept else [EARLIER, ""]
    for i in range(len(lines) - 1):
        if lines[i].startswith("|") and lines[i + 1].startswith("|---"):
            return "\n".join(lines[:i + 2] + [row] + lines[i + 2:])
    rest = ["", *lines[2:]] if lines[2:] else []
    return "\n".join(lines[:2] + header.strip("\n").splitlines() + [row] + rest)


def publish(section: str, md: str, write: bool) -> int:
    """Print a benchmark's Markdown and, with ``write``, put it in its section of bench/RESULTS.md; 0."""
    print(md)
    if write:
        write_section(section, md)
    return 0


def demo_map(store_root: str):  # noqa: ANN201 - covpath.coverage.CoverageMap
    """The demo city's map of the three default bands in ``store_root``, built there first when missing
    (as ``covpath build-map --city demo``)."""
    from covpath.bands import DEFAULT_BANDS
    from covpath.demo import demo_city
    from covpath.store import Store
    from covpath.volume import MapSpec

    store = Store(store_root)
    city = demo_city()
    spec = MapSpec(city_id=city.city_id, bands=tuple(DEFAULT_BANDS.values()), area=city.meta.area)
    if store.map_state(spec.map_id) != "complete":
        print(f"building the demo map {spec.map_id} into {store_root} ...", flush=True)
        store.put_city(city)
        store.build_map(city, spec)
    return store.open_map(spec.map_id)
