"""What every benchmark shares: the machine line and the writer of its section of bench/RESULTS.md."""

from __future__ import annotations

import os
import platform
import subprocess
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"


def machine() -> str:
    """Cores, CPU model, Python, date and time, and the load average (the machine may be shared)."""
    cpu = "unknown CPU"
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name"):
                cpu = line.split(":", 1)[1].strip()
    except OSError:
        pass
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    return (f"nproc {os.cpu_count()}, {cpu}, Python {platform.python_version()}, "
            f"{time.strftime('%Y-%m-%d %H:%M')}, load average at start {load}")


def write_section(section: str, body: str) -> None:
    """Replace (or append) the level-2 section headed ``section`` of bench/RESULTS.md with ``body``."""
    text = RESULTS.read_text() if RESULTS.exists() else "# Benchmark results\n"
    if section in text:
        head, rest = text.split(section, 1)
        nxt = rest.find("\n## ")
        tail = rest[nxt:] if nxt >= 0 else ""
        text = head + section + "\n\n" + body.strip("\n") + "\n" + tail
    else:
        text = text.rstrip() + "\n\n" + section + "\n\n" + body.strip("\n") + "\n"
    RESULTS.write_text(text)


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
