"""The ``covpath`` command line.

Commands register themselves in :data:`~covpath.cli._common.COMMANDS` with
:func:`~covpath.cli._common.command` (:mod:`.maps`: cities and maps; :mod:`.plan`: planning and the
evaluation; :mod:`.raytrace`: ray-traced validation and calibration; :mod:`.airspace`: geozones and
checks of missions planned elsewhere; :mod:`.fleet`: fleets); each gets the parsed arguments and
returns an exit code. Domain errors print ``error: <field>: <reason>`` and exit with status 2; a closed
output pipe (``covpath maps | head -1``) ends quietly. The store root comes from ``--store`` or
``$COVPATH_STORE`` (default ``./data/store``); files are written to the current directory unless an
option names another place.
"""

from __future__ import annotations

import argparse
import gc
import inspect
import os
import sys

from covpath.cli import airspace as _airspace  # noqa: F401 - registers its commands
from covpath.cli import fleet as _fleet  # noqa: F401 - registers its commands
from covpath.cli import maps as _maps  # noqa: F401 - registers its commands
from covpath.cli import plan as _plan  # noqa: F401 - registers its commands
from covpath.cli import raytrace as _raytrace  # noqa: F401 - registers its commands
from covpath.cli._common import COMMANDS, HelpFormatter
from covpath.errors import CovpathError

DEFAULT_STORE = "data/store"

DESCRIPTION = """\
covpath: 3D SINR coverage maps of a city (4G 1.8 GHz, 5G 3.5 GHz, 5G 28 GHz) and coverage-aware UAV
path planning on them.

Start with the built-in demo city:
  covpath build-map --city demo
  covpath plan --map demo --from 104300,196200 --to 105200,195300
  covpath evaluate --map demo --pairs 300
"""


class _Version(argparse.Action):
    """``--version``: the installed package's version, looked up only when asked (importing
    :mod:`importlib.metadata` costs ~30 ms of every command's start)."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS, **kw: object) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="show the version and exit")

    def __call__(self, parser: argparse.ArgumentParser, *_a: object) -> None:
        from importlib.metadata import PackageNotFoundError, version

        try:
            v = version("covpath")
        except PackageNotFoundError:  # a source tree on sys.path, not installed
            v = "unknown"
        print(f"covpath {v}")
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered command."""
    parser = argparse.ArgumentParser(prog="covpath", description=DESCRIPTION, formatter_class=HelpFormatter)
    parser.add_argument("--store", default=os.environ.get("COVPATH_STORE", DEFAULT_STORE),
                        help="store root: a folder or an fsspec URL such as s3://bucket/covpath "
                        "(env COVPATH_STORE)")
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (configure, fn) in COMMANDS.items():
        doc = inspect.cleandoc(fn.__doc__ or "")
        summary = " ".join(doc.split("\n\n", 1)[0].split())  # the first paragraph: a whole sentence
        p = sub.add_parser(name, help=summary, description=doc, formatter_class=HelpFormatter)
        configure(p)
        p.set_defaults(_fn=fn)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``covpath`` script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args._fn(args))
    except CovpathError as e:
        if len(e.problems) > 1:
            print(f"error: {len(e.problems)} problems:", file=sys.stderr)
            for field, reason in e.problems:
                print(f"  {field + ': ' if field else ''}{reason}", file=sys.stderr)
        else:
            print(f"error: {e.field + ': ' if e.field else ''}{e.reason}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader went away (`covpath maps | head -1`): stop quietly; point stdout at devnull so the
        # interpreter's final flush does not raise again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def run() -> None:
    """The ``covpath`` script: :func:`main`, then exit without the interpreter's final garbage collections.

    At exit CPython collects every object cycle of every module (numba's types and dispatchers, LLVM,
    scipy, zarr, pydantic's schemas), which took 0.39-0.53 s after a ~1.7 s cold ``covpath plan`` (the
    2-core machine of bench/RESULTS.md); memory the OS reclaims anyway. :func:`gc.freeze` moves every
    object out of the collector's reach first (0.05 s), so the process exits as soon as the command is
    done; exit handlers and thread joins run as usual, and objects freed by reference count are freed as
    before. The collector also runs every 10,000 net allocations instead of 700: the imports of a command
    allocate ~1e6 objects, which took 362 collections (0.15-0.17 s of a cold plan) and now take 24
    (0.09 s)."""
    gc.set_threshold(10_000, 10, 10)
    code = main()
    gc.freeze()
    sys.exit(code)


__all__ = ["COMMANDS", "build_parser", "main", "run"]
