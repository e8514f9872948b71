"""What every ``covpath`` command shares: the command registry, the help format, the store and the
parsing of positions, parameters and band lists."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

from covpath import specs
from covpath.errors import InvalidInput

Handler = Callable[[argparse.Namespace], int]
Configure = Callable[[argparse.ArgumentParser], None]
COMMANDS: dict[str, tuple[Configure, Handler]] = {}
"""The commands by name, in registration order: ``(configure(parser), handler(args) -> exit code)``."""


def command(name: str, configure: Configure) -> Callable[[Handler], Handler]:
    """Register ``fn(args) -> int`` as subcommand ``name``; ``configure`` adds its arguments. The first
    paragraph of ``fn``'s docstring is the command's help line, the whole docstring its description."""

    def deco(fn: Handler) -> Handler:
        if not (fn.__doc__ or "").strip():
            raise ValueError(f"command {name!r} needs a docstring: it is its help")
        COMMANDS[name] = (configure, fn)
        return fn

    return deco


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Help with every option's default (those that have one), descriptions as written (paragraphs and
    examples kept)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if d is None or d is False or d == argparse.SUPPRESS or "default" in text:
            return text
        if not action.option_strings:
            return text
        return f"{text} (default: {d})"


def say(*parts: Any) -> None:
    """Print to stdout (a closed pipe ends the command quietly: see :func:`covpath.cli.main`)."""
    print(*parts)
    sys.stdout.flush()


def open_store(args: argparse.Namespace):  # noqa: ANN201 - covpath.store.Store
    """The store of ``--store``."""
    from covpath.store import Store

    return Store(args.store)


def resolve_city(store, ref: str):  # noqa: ANN001, ANN201 - Store -> City
    """``demo`` (built in; stored on first use) or the id of a city in the store."""
    if ref == "demo":
        from covpath.demo import demo_city

        city = demo_city()
        store.put_city(city)
        return city
    return store.get_city(ref)


DEFAULT_BANDS = ",".join(specs.DEFAULT_BANDS)
"""The bands ``build-map`` builds by default (:data:`covpath.specs.DEFAULT_BANDS`), comma-separated."""


def open_map_ref(store, ref: str):  # noqa: ANN001, ANN201 - Store -> CoverageMap
    """A map id, or ``demo``: the map ``covpath build-map --city demo`` builds with its defaults. A map
    the store lacks is a :class:`~covpath.errors.NotFound` that says which command builds or lists maps."""
    from covpath.errors import NotFound

    demo = ref == specs.DEMO
    if demo:
        ref = specs.demo_map_spec().map_id
    try:
        return store.open_map(ref)
    except NotFound:
        hint = ("the demo map is not built in this store: `covpath build-map --city demo` builds it "
                "(or `make run`, through the service)" if demo else
                "`covpath maps` lists the maps of this store; `covpath build-map` builds one")
        raise NotFound(f"no map {ref!r} in {store.url}: {hint}", "map") from None


def parse_bands(text: str) -> tuple:
    """``"lte1800,nr3500"`` -> the bands (:func:`covpath.bands.resolve_bands`)."""
    from covpath.bands import resolve_bands

    return resolve_bands([b.strip() for b in text.split(",") if b.strip()])


def parse_position(text: str, lonlat: bool, alt: str, name: str) -> dict[str, float]:
    """``X,Y`` or ``X,Y,ALT`` (``LON,LAT[,ALT]`` with ``lonlat``) -> a position dict."""
    try:
        v = [float(t) for t in text.split(",")]
    except ValueError:
        raise InvalidInput(f"{text!r} is not X,Y or X,Y,ALT", name) from None
    if len(v) not in (2, 3):
        raise InvalidInput(f"{text!r} is not X,Y or X,Y,ALT", name)
    keys = ("lon", "lat") if lonlat else ("x", "y")
    out: dict[str, float] = dict(zip(keys, v[:2], strict=True))
    if len(v) == 3:
        out["agl" if alt == "agl" else "z"] = v[2]
    return out


def parse_params(items: list[str] | None) -> dict[str, Any]:
    """``["w=0.2", "shape=step"]`` -> ``{"w": 0.2, "shape": "step"}`` (values as JSON, else strings)."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep:
            raise InvalidInput(f"{item!r} is not KEY=VALUE", "param")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def parse_numbers(text: str | None, name: str) -> tuple[float, ...]:
    """``"0,0.05,1"`` -> ``(0.0, 0.05, 1.0)``; :class:`InvalidInput` naming ``name`` otherwise."""
    try:
        return tuple(float(t) for t in (text or "").split(",") if t.strip())
    except ValueError:
        raise InvalidInput(f"{text!r} is not a comma-separated list of numbers", name) from None
