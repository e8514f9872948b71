"""Helpers shared by the tests of covpath.loaders (``tests/core/test_loaders_*.py``).

Imported as ``from loaders_support import ...``: pytest puts ``tests/core`` on ``sys.path`` (rootdir-less
test folders, the default ``prepend`` import mode), as for ``tests/e2e/e2e_support.py``.
"""

from __future__ import annotations

import pytest

from covpath.city import Site

EPSG = 31370  # Belgian Lambert 72, metres
X0, Y0 = 150_000.0, 170_000.0  # top-left corner of the test rasters


def site(x: float = X0 + 20.5, y: float = Y0 - 20.5, sid: str = "s1") -> Site:
    return Site(id=sid, x=x, y=y, height_agl=25.0)


def assert_invalid(exc_info: pytest.ExceptionInfo, field: str) -> None:
    assert exc_info.value.field == field, (exc_info.value.field, exc_info.value.reason)
    assert exc_info.value.reason


def fc(*features: dict, **extra) -> dict:
    return {"type": "FeatureCollection", "features": list(features), **extra}
