"""The layer picture of the README ("Layers"), checked on the imports of every module under src/.

Each package of ``src`` sits on the packages listed for it in :data:`LAYERS` (and, through them,
on everything below those). A module may import its own package and anything below it, never a
package above it or beside it; the entry points (``src/*.py``, e.g. ``python -m src.train``, and the
``__main__`` modules, e.g. ``python -m src.pdr``) sit on top and no package imports them. Every import counts, lazy ones inside functions included.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"

# package -> the packages directly below it (the README's picture, bottom to top)
LAYERS: dict[str, tuple[str, ...]] = {
    "utils": (),
    "imu": ("utils",),
    "pdr": ("imu",),
    "data": ("utils",),
    "models": ("data",),
    "retrieval": ("models",),
    "training": ("retrieval",),
    "fusion": ("pdr", "retrieval"),     # retrieval hands fusion its candidate positions
    "localization": ("fusion", "training"),
}
ENTRY = "<entry points>"

# Known breaches of the picture, each with its owner and way out; the tests fail on any other one
# and on an entry here that no longer happens (remove it then).
KNOWN: dict[tuple[str, str], str] = {}


def below(layers: dict[str, tuple[str, ...]]) -> dict[str, set[str]]:
    """Transitive closure: every package a package may import (itself included)."""
    out: dict[str, set[str]] = {}

    def visit(p: str, path: tuple[str, ...]) -> set[str]:
        if p in path:
            raise AssertionError(f"LAYERS has a cycle: {' -> '.join(path + (p,))}")
        if p not in out:
            out[p] = {p}.union(*(visit(q, path + (p,)) for q in layers[p]))
        return out[p]

    for p in layers:
        visit(p, ())
    return out


def package_of(module: str, packages: set[str]) -> str | None:
    """``src.data.tokyo`` -> ``data``; ``src.train`` and ``src.<pkg>.__main__`` (``python -m src.pdr``) -> the
    entry points; other modules -> None."""
    parts = module.split(".")
    if parts[0] != "src" or len(parts) < 2:
        return None
    if parts[-1] == "__main__":
        return ENTRY
    return parts[1] if parts[1] in packages else ENTRY


def module_imports(path: Path, src: Path) -> list[tuple[str, int]]:
    """(imported module, line) for every import of one file, relative imports resolved."""
    rel = path.relative_to(src.parent).with_suffix("")
    here = list(rel.parts[:-1])  # the package holding the module (also for an __init__.py)
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = here[: len(here) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            out.append((base, node.lineno))
            out += [(f"{base}.{a.name}", node.lineno) for a in node.names]
    return out


def package_graph(src: Path, packages: set[str]) -> dict[tuple[str, str], list[str]]:
    """(importing package, imported package) -> the 'file:line' places of those imports."""
    edges: dict[tuple[str, str], list[str]] = {}
    for f in sorted(src.rglob("*.py")):
        me = package_of(".".join(f.relative_to(src.parent).with_suffix("").parts), packages)
        for mod, line in module_imports(f, src):
            them = package_of(mod, packages)
            if them is not None and them != me:
                edges.setdefault((me, them), []).append(f"{f.relative_to(src.parent)}:{line}")
    return edges


def violations(src: Path, layers: dict[str, tuple[str, ...]], known=()) -> list[str]:
    allowed = below(layers)
    problems = []
    for (me, them), where in sorted(package_graph(src, set(layers)).items()):
        where = sorted(set(where), key=lambda w: (w.split(":")[0], int(w.split(":")[1])))
        if (me, them) in known:
            continue
        if them == ENTRY:
            problems.append(f"{me} imports an entry point ({', '.join(where)})")
        elif me != ENTRY and them not in allowed[me]:
            problems.append(f"{me} imports {them}, which is not below it ({', '.join(where)})")
    return problems


def cycles(src: Path, packages: set[str], known=()) -> list[list[str]]:
    """Cycles of the package graph (one per strongly connected component of size > 1)."""
    graph: dict[str, set[str]] = {}
    for (a, b) in package_graph(src, packages):
        if (a, b) not in known:
            graph.setdefault(a, set()).add(b)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return found


def test_every_package_is_placed_in_the_picture():
    packages = {p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert packages == set(LAYERS), f"place these packages in LAYERS (and the README): {packages ^ set(LAYERS)}"


def test_no_package_imports_one_above_it():
    assert violations(SRC, LAYERS, KNOWN) == []


def test_no_cycle_between_packages():
    assert cycles(SRC, set(LAYERS), KNOWN) == []


def test_known_breaches_still_exist():
    edges = package_graph(SRC, set(LAYERS))
    gone = [k for k in KNOWN if k not in edges]
    assert not gone, f"fixed, remove from KNOWN: {gone}"


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    src = tmp_path / "src"
    for name, text in files.items():
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        (src / name).write_text(text)
    return src


def test_the_checker_finds_upward_imports_cycles_and_entry_points(tmp_path):
    src = _tree(tmp_path, {
        "__init__.py": "", "train.py": "import src.b\n",
        "a/__init__.py": "", "a/x.py": "def f():\n    from src.b.y import g\n",   # lazy, upward
        "b/__init__.py": "", "b/y.py": "from src.a import x\nfrom ..train import main\n",  # relative
        "a/__main__.py": "import src.b.y\n",   # python -m src.a: an entry point, may import anything
    })
    layers = {"a": (), "b": ("a",)}
    found = violations(src, layers)
    assert any(p.startswith("a imports b") and "src/a/x.py:2" in p for p in found), found
    assert any(p.startswith("b imports an entry point") and "src/b/y.py:2" in p for p in found), found
    assert len(found) == 2  # b -> a and train -> b are allowed
    assert cycles(src, set(layers)) == [[ENTRY, "a", "b"]]  # b -> train -> b closes one too
    with pytest.raises(AssertionError, match="cycle"):
        below({"a": ("b",), "b": ("a",)})
