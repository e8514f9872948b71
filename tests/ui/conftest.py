"""Fixtures of the browser tests: the real service (as in tests/e2e) and headless Chromium (Selenium).

Chromium and its driver are Debian's ``chromium`` and ``chromium-driver`` packages. When they are
missing, :func:`ensure_chromium` installs them with apt-get (CI runs as root with apt access); set
``COVPATH_UI_NO_INSTALL=1`` to skip the tests instead.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "e2e"))

from e2e_support import API_KEY, MAP_REQUEST, build, session_stack  # noqa: E402

from services.procs import Stack  # noqa: E402

CHROMIUM = ("/usr/bin/chromium", "/usr/bin/chromedriver")
APT = "apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver"


def ensure_chromium() -> tuple[str, str]:
    """Paths of chromium and chromedriver, installing Debian's packages when they are missing."""
    found = shutil.which("chromium") or CHROMIUM[0], shutil.which("chromedriver") or CHROMIUM[1]
    if all(os.path.exists(p) for p in found):
        return found
    if os.environ.get("COVPATH_UI_NO_INSTALL"):
        pytest.skip("chromium / chromedriver missing and COVPATH_UI_NO_INSTALL is set")
    sudo = [] if os.geteuid() == 0 else (["sudo", "-n"] if shutil.which("sudo") else None)
    if sudo is None or not shutil.which("apt-get"):
        pytest.fail("chromium and chromedriver are missing and cannot be installed here "
                    f"(needs root + apt-get): run `{APT}`")
    r = subprocess.run([*sudo, "sh", "-c", APT], capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        pytest.fail(f"installing chromium failed ({r.returncode}):\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    found = shutil.which("chromium") or CHROMIUM[0], shutil.which("chromedriver") or CHROMIUM[1]
    assert all(os.path.exists(p) for p in found), found
    return found


@pytest.fixture(scope="session")
def ui_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    with session_stack(tmp_path_factory.mktemp("ui-stack")) as s:
        yield s


@pytest.fixture(scope="session")
def ui_client(ui_stack: Stack) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=ui_stack.base_url, headers={"X-API-Key": API_KEY}, timeout=60) as c:
        yield c


@pytest.fixture(scope="session")
def ui_map(ui_client: httpx.Client) -> dict[str, Any]:
    """The small demo map (lte1800, mmw28), built through the service."""
    return build(ui_client, MAP_REQUEST)


@pytest.fixture(scope="session")
def downloads(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("downloads")


@pytest.fixture(scope="session")
def browser(tmp_path_factory: pytest.TempPathFactory, downloads: Path) -> Iterator[Any]:
    webdriver = pytest.importorskip("selenium.webdriver")
    from selenium.webdriver.chrome.service import Service

    chromium, driver = ensure_chromium()
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--window-size=1500,1900",
                 f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}"):
        opts.add_argument(flag)
    opts.add_experimental_option("prefs", {
        "download.default_directory": str(downloads), "download.prompt_for_download": False,
        "download.directory_upgrade": True, "safebrowsing.enabled": False,
    })
    d = webdriver.Chrome(options=opts, service=Service(executable_path=driver))
    d.set_script_timeout(60)
    # headless Chrome needs downloads allowed explicitly
    d.execute_cdp_cmd("Page.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(downloads)})
    try:
        yield d
    finally:
        d.quit()
