"""No two modules of the packages import each other, directly or round a longer circle: every import
counts, at module level and inside a function (a function-local import hides a circle from the
interpreter's start-up, not from the design), relative imports resolved, and ``from pkg import name``
as an import of ``pkg.name`` when that is a module. A circle is named by its modules."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("epsrig", "procedures", "identification", "rig", "estimator")


def modules(root: Path, packages=PACKAGES) -> dict[str, Path]:
    """Dotted module name -> file, for every module of `packages` under `root` (a package is its
    ``__init__``)."""
    out = {}
    for pkg in packages:
        for p in sorted((root / pkg).rglob("*.py")):
            parts = p.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


def imported(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The modules of `known` that module `name` (file `path`) imports anywhere in its code."""
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            targets = [target] + [f"{target}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            # an attribute (or a module outside the packages) counts as the nearest module above it
            while t and t not in known:
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def import_graph(root: Path, packages=PACKAGES) -> dict[str, set[str]]:
    known = modules(root, packages)
    return {m: imported(m, p, known) for m, p in known.items()}


def test_the_packages_have_no_import_circle():
    found = circles(import_graph(REPO))
    assert not found, "import circles: " + "; ".join(" <-> ".join(c) for c in found)


def _graph(root: Path) -> dict[str, set[str]]:
    return import_graph(root, ("rig",))


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, src in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(src)
    return tmp_path


@pytest.mark.parametrize("files, circle", [
    # a function-local import closes the circle as much as a module-level one
    ({"rig/__init__.py": "", "rig/a.py": "import rig.b\n",
      "rig/b.py": "def f():\n    from rig import a\n    return a\n"}, ["rig.a", "rig.b"]),
    # relative imports, three modules round
    ({"rig/__init__.py": "", "rig/sim/__init__.py": "", "rig/sim/x.py": "from . import y\n",
      "rig/sim/y.py": "from .z import thing\n", "rig/sim/z.py": "from ..sim import x\nthing = 1\n"},
     ["rig.sim.x", "rig.sim.y", "rig.sim.z"]),
    # `from pkg import module` imports the module; a package's __init__ is the package
    ({"rig/__init__.py": "from rig import c\n", "rig/c.py": "import rig\n"}, ["rig", "rig.c"]),
])
def test_a_circle_is_found_and_named(tmp_path, files, circle):
    assert circles(_graph(_tree(tmp_path, files))) == [circle]


def test_a_one_way_import_is_no_circle(tmp_path):
    graph = _graph(_tree(tmp_path, {"rig/__init__.py": "", "rig/a.py": "from rig.b import name\n",
                                    "rig/b.py": "name = 1\n\ndef f():\n    import rig.c\n",
                                    "rig/c.py": "import numpy\nx = 2\n"}))
    assert graph["rig.a"] == {"rig.b"} and graph["rig.b"] == {"rig.c"}
    assert circles(graph) == []
