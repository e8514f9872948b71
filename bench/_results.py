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
