"""The import structure of the code: the core never imports the services or a web/queue library, no two
modules import each other (directly or around a circle), and no module imports its own package (a
package's ``__init__`` registers its submodules, never the other way round). Every import counts:
function-level ones and those in ``if TYPE_CHECKING:`` blocks included (a type-only cycle is a knot too)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN_IN_CORE = ("services", "fastapi", "starlette", "celery", "kombu", "redis", "uvicorn")


def _modules(base: Path) -> dict[str, Path]:
    out = {}
    for p in base.rglob("*.py"):
        parts = p.relative_to(base).with_suffix("").parts
        if parts[-1] == "__main__":
            continue
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def _imports(path: Path, modules: set[str] | None = None) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and not node.level:
            subs = {f"{node.module}.{a.name}" for a in node.names}
            found = subs & (modules or set())
            names.update(found)  # `from pkg import sub`: the submodule, not the package
            if found != subs:
                names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


def _graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (covpath.* from shared/, services.*)."""
    mods = {**_modules(ROOT / "shared"), **{f"services.{k}" if k else "services": v
                                            for k, v in _modules(ROOT / "services").items()}}
    names = set(mods)
    return {m: {d for d in _imports(p, names) if d in mods and d != m} for m, p in mods.items()}


def test_the_core_does_not_import_the_services() -> None:
    for name, path in _modules(ROOT / "shared").items():
        bad = sorted(i for i in _imports(path) if i.split(".")[0] in FORBIDDEN_IN_CORE)
        assert not bad, f"{name} imports {bad}"


def test_no_module_imports_its_own_package() -> None:
    for name, deps in _graph().items():
        up = sorted(d for d in deps if name.startswith(d + "."))
        assert not up, f"{name} imports its package {up}"


def test_no_import_cycles() -> None:
    graph = _graph()
    # a package's __init__ importing its own submodules is its registry, not a cycle
    edges = {m: {d for d in ds if not d.startswith(m + ".")} for m, ds in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(v: str) -> None:
        state[v] = 1
        stack.append(v)
        for w in sorted(edges.get(v, ())):
            if state.get(w) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack[stack.index(w):], w]))
            if w not in state:
                visit(w)
        stack.pop()
        state[v] = 2

    for v in sorted(edges):
        if v not in state:
            visit(v)
