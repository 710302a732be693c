"""The shape of ``src/sdsef``, read from the source: floors, no cycles, no private names, JAX where it belongs, short files.

Every ``import`` and ``from ... import`` statement counts, wherever it stands: a
lazy import inside a function closes a cycle as surely as one at the top, only
later (when the function first runs). The graph is built with :mod:`ast`, so
nothing is imported to check it.

No module is longer than :data:`MAX_MODULE_LINES` lines, no function or method
longer than :data:`MAX_FUNCTION_LINES` (decorators and docstring included): the
sizes issue 14 set, so that each piece can be read whole.

Every module belongs to a package, and the packages stand in floors (:data:`FLOORS`):
a package imports only the packages its row names, each on a lower floor, so that
following any call through the code never climbs back up (docs/design/architecture.md).
"""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
# Importing any of these loads JAX (optax imports it).
JAX = {"jax", "jaxlib", "optax"}
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80

#: ``{package: (floor, the packages it may import)}``. The façade (``sdsef`` itself) sits above
#: everything and imports its names lazily; ``sdsef.__main__`` counts as ``cli``.
FLOORS: dict[str, tuple[int, frozenset[str]]] = {
    "core": (0, frozenset()),
    "data": (1, frozenset({"core"})),
    "model": (1, frozenset({"core"})),
    "runtime": (1, frozenset({"core"})),
    "export_c": (2, frozenset({"core", "runtime"})),
    "analysis": (2, frozenset({"core", "data", "model"})),
    "training": (3, frozenset({"core", "data", "model", "analysis"})),
    "plot": (3, frozenset({"core", "data", "model", "analysis"})),
    "parallel": (4, frozenset({"core", "data", "model", "training"})),
    "sim": (4, frozenset({"core", "runtime", "plot"})),
    "bench": (5, frozenset({"core", "data", "model", "analysis", "training", "plot", "parallel"})),
    "sweep": (6, frozenset({"core", "data", "model", "training", "parallel", "bench"})),
    "cli": (
        7,
        frozenset(
            {
                "core",
                "data",
                "model",
                "runtime",
                "export_c",
                "analysis",
                "training",
                "plot",
                "parallel",
                "sim",
                "bench",
                "sweep",
            }
        ),
    ),
    "": (8, frozenset({"core"})),  # the façade: __version__ and the lazy-export helper
}
#: Packages that never load JAX, whatever is imported from them (``sim.figures`` draws with
#: :mod:`sdsef.plot`, lazily, and is the one exception).
JAX_FREE = {"core", "data", "runtime", "export_c", "sim"}
JAX_EXCEPTIONS = {"sdsef.sim.figures"}


def modules(src: Path) -> dict[str, Path]:
    """``{dotted name: file}`` of every module under ``src``; a package is its ``__init__.py``."""
    found = {}
    for path in sorted(src.rglob("*.py")):
        parts = path.relative_to(src).with_suffix("").parts
        found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def _base(name: str, path: Path, node: ast.ImportFrom) -> str:
    """The module a ``from`` statement names, relative ones (``from . import x``) resolved."""
    if node.level == 0:
        return node.module or ""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    package = package[: len(package) - node.level + 1]
    return ".".join([*package, node.module] if node.module else package)


def imports(name: str, path: Path) -> list[tuple[str, str | None, int]]:
    """``(module, imported name or None, line)`` for every import statement of the file, lazy ones included."""
    out: list[tuple[str, str | None, int]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            out += [(alias.name, None, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            out += [(_base(name, path, node), alias.name, node.lineno) for alias in node.names]
    return out


def _target(module: str, imported: str | None, known: set[str]) -> str:
    """The module an import loads: ``a.b`` for ``from a import b`` where that is a module, else ``a``;
    for ``import a.b.c`` the longest known prefix; third-party modules by their top-level name."""
    if imported is not None and f"{module}.{imported}" in known:
        return f"{module}.{imported}"
    while "." in module and module not in known:
        module = module.rsplit(".", 1)[0]
    return module


def import_graph(src: Path) -> dict[str, set[str]]:
    """``{module: the modules it imports}``.

    A package's own ``__init__`` is no edge of its submodules (every one would
    close a cycle with a package that imports them); :func:`import_chain`
    follows them, since importing ``a.b`` does run ``a/__init__.py``.
    """
    found = modules(src)
    known = set(found)
    graph = {}
    for name, path in found.items():
        targets = {_target(module, imported, known) for module, imported, _ in imports(name, path)}
        graph[name] = targets - {name}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle among the graph's own modules, as ``[a, b, ..., a]``; None if there is none."""
    done: set[str] = set()
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        if node in path:
            return [*path[path.index(node) :], node]
        if node in done or node not in graph:
            return None
        path.append(node)
        for target in sorted(graph[node]):
            cycle = visit(target)
            if cycle is not None:
                return cycle
        path.pop()
        done.add(node)
        return None

    for node in sorted(graph):
        cycle = visit(node)
        if cycle is not None:
            return cycle
    return None


def private_imports(src: Path) -> list[str]:
    """``file:line: from x import _name`` for every private name taken from another module (dunders are public)."""
    bad = []
    for name, path in modules(src).items():
        for module, imported, line in imports(name, path):
            if imported is not None and imported.startswith("_") and not imported.endswith("__"):
                bad.append(f"{path.relative_to(src)}:{line}: from {module} import {imported}")
    return bad


def import_chain(graph: dict[str, set[str]], start: str, targets: set[str]) -> list[str] | None:
    """The shortest chain of imports by which importing ``start`` loads one of ``targets``; None if none does.

    Importing ``a.b.c`` runs ``a/__init__.py`` and ``a/b/__init__.py`` first: they are followed too.
    """
    came_from: dict[str, str | None] = {start: None}
    todo = [start]
    while todo:
        node = todo.pop(0)
        if node in targets:
            chain = [node]
            while (previous := came_from[chain[-1]]) is not None:
                chain.append(previous)
            return chain[::-1]
        packages = [node.rsplit(".", k)[0] for k in range(1, node.count(".") + 1)]
        for target in [*sorted(graph.get(node, ())), *packages]:
            if target not in came_from:
                came_from[target] = node
                todo.append(target)
    return None


def long_modules(src: Path, limit: int = MAX_MODULE_LINES) -> list[str]:
    """``file:1: N lines`` for every module of more than ``limit`` lines."""
    bad = []
    for path in modules(src).values():
        length = len(path.read_text(encoding="utf-8").splitlines())
        if length > limit:
            bad.append(f"{path.relative_to(src)}:1: {length} lines")
    return bad


def long_functions(src: Path, limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """``file:line: name N lines`` for every function or method of more than ``limit`` lines.

    A function runs from its first decorator to its last line, docstring
    included; a nested function or a method counts on its own too, named
    ``outer.inner`` / ``Class.method``.
    """
    bad = []

    def visit(node: ast.AST, path: Path, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            name = prefix
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                name = f"{prefix}{child.name}."
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                first = min([child.lineno, *(d.lineno for d in child.decorator_list)])
                length = (child.end_lineno or child.lineno) - first + 1
                if length > limit:
                    bad.append(f"{path.relative_to(src)}:{first}: {name[:-1]} {length} lines")
            visit(child, path, name)

    for path in modules(src).values():
        visit(ast.parse(path.read_text(encoding="utf-8"), str(path)), path, "")
    return bad


def package_of(module: str, root: str = "sdsef") -> str | None:
    """The package of a module of ``root`` (``""`` for the façade); None for a module of another distribution."""
    parts = module.split(".")
    if parts[0] != root:
        return None
    if len(parts) == 1:
        return ""
    return "cli" if parts[1] == "__main__" else parts[1]


def climbing_imports(graph: dict[str, set[str]], floors: dict, root: str = "sdsef") -> list[str]:
    """``a -> b`` for every import from one package into another that the floor table does not allow."""
    bad = []
    for module, targets in sorted(graph.items()):
        source = package_of(module, root)
        for target in sorted(targets):
            package = package_of(target, root)
            if package is None or package == source or source is None:
                continue
            if package not in floors[source][1]:
                bad.append(f"{module} -> {target}")
    return bad


# -- the checks, on src/sdsef -------------------------------------------------------------


def test_every_module_is_in_a_package_of_the_floor_table():
    assert {package_of(name) for name in modules(SRC)} <= set(FLOORS)
    root_files = sorted(p.name for p in (SRC / "sdsef").glob("*.py"))
    assert root_files == ["__init__.py", "__main__.py"], f"modules loose in src/sdsef: {root_files}"


def test_no_package_exports_a_name_that_hides_one_of_its_modules():
    # ``from sdsef.parallel import fits`` must be the module: a function of the same name exported by
    # the package would take the attribute, and ``import sdsef.parallel.fits as m`` would bind the function.
    found = modules(SRC)
    bad = []
    for name, path in found.items():
        if path.name != "__init__.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module != name:  # ``from pkg import module`` binds the module
                bad += [f"{name}.{a.asname or a.name}" for a in node.names if f"{name}.{a.asname or a.name}" in found]
    assert bad == [], "package names that hide a module of the package: " + ", ".join(sorted(bad))


def test_the_floor_table_only_points_down():
    for package, (floor, allowed) in FLOORS.items():
        for below in allowed:
            assert FLOORS[below][0] < floor, (
                f"{package or 'sdsef'} (floor {floor}) may import {below} (floor {FLOORS[below][0]})"
            )


def test_no_import_climbs_a_floor():
    bad = climbing_imports(import_graph(SRC), FLOORS)
    assert bad == [], "imports the floor table does not allow (tests/test_layering.py FLOORS):\n" + "\n".join(bad)


def test_the_jax_free_packages_never_load_jax():
    graph = import_graph(SRC)
    for module in sorted(graph):
        if package_of(module) in JAX_FREE and module not in JAX_EXCEPTIONS:
            chain = import_chain(graph, module, JAX)
            assert chain is None, f"{module} loads JAX: " + " -> ".join(chain or [])


def test_no_import_cycle():
    cycle = find_cycle(import_graph(SRC))
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_no_private_name_is_imported_from_another_module():
    assert private_imports(SRC) == []


def test_no_module_is_longer_than_500_lines():
    bad = long_modules(SRC)
    assert bad == [], f"modules over {MAX_MODULE_LINES} lines (split them):\n" + "\n".join(bad)


def test_no_function_is_longer_than_80_lines():
    bad = long_functions(SRC)
    assert bad == [], f"functions over {MAX_FUNCTION_LINES} lines (split them):\n" + "\n".join(bad)


# -- the checker finds what it looks for ----------------------------------------------------


@pytest.fixture
def planted(tmp_path: Path) -> Path:
    """A package with a lazy cycle (a -> b -> a), a relative import, a private import and JAX under ``pkg.rt``."""
    pkg = tmp_path / "pkg"
    (pkg / "rt").mkdir(parents=True)
    files = {
        "__init__.py": "",
        "a.py": "def f():\n    from pkg import b\n",
        "b.py": "from .a import _helper\n",
        "c.py": "from pkg import __version__\nimport numpy\n",
        "rt/__init__.py": "from pkg.rt import step\n",
        "rt/step.py": "from pkg import c\n\n\ndef g():\n    import pkg.d\n",
        "d.py": "import jax.numpy\n",
    }
    for name, text in files.items():
        (pkg / name).write_text(text, encoding="utf-8")
    return tmp_path


def test_the_checker_finds_a_lazy_cycle_a_private_import_and_jax(planted: Path):
    graph = import_graph(planted)
    assert graph["pkg.a"] == {"pkg.b"} and graph["pkg.b"] == {"pkg.a"} and graph["pkg.c"] == {"pkg", "numpy"}
    assert graph["pkg.rt"] == {"pkg.rt.step"}  # a package importing its own submodule is no cycle
    assert find_cycle(graph) == ["pkg.a", "pkg.b", "pkg.a"]
    assert private_imports(planted) == ["pkg/b.py:1: from pkg.a import _helper"]  # not __version__
    assert import_chain(graph, "pkg.rt", JAX) == ["pkg.rt", "pkg.rt.step", "pkg.d", "jax"]
    assert import_chain(graph, "pkg.rt.step", {"numpy"}) == ["pkg.rt.step", "pkg.c", "numpy"]
    del graph["pkg.b"]
    assert find_cycle(graph) is None


def test_the_floor_check_finds_an_import_that_climbs(planted: Path):
    floors = {
        "": (2, frozenset()),
        "a": (0, frozenset()),
        "b": (0, frozenset()),
        "c": (1, frozenset({"a"})),
        "d": (0, frozenset()),
        "rt": (1, frozenset({"c"})),
    }
    graph = import_graph(planted)
    # a -> b sideways (same floor, not allowed); b -> a too; c -> the façade (upwards); rt.step -> d (not in its row).
    assert climbing_imports(graph, floors, root="pkg") == [
        "pkg.a -> pkg.b",
        "pkg.b -> pkg.a",
        "pkg.c -> pkg",
        "pkg.rt.step -> pkg.d",
    ]
    floors["rt"] = (1, frozenset({"c", "d"}))
    assert "pkg.rt.step -> pkg.d" not in climbing_imports(graph, floors, root="pkg")


def test_the_length_checks_find_a_long_module_and_long_functions(tmp_path: Path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()

    def function(name: str, decorated: bool = False) -> str:
        """80 lines (the limit) from ``def`` to ``return``, 81 with a decorator."""
        body = "".join(f"    x{i} = {i}\n" for i in range(78))
        return ("@staticmethod\n" if decorated else "") + f"def {name}():\n{body}    return 0\n"

    files = {
        "__init__.py": "",
        "short.py": function("f"),
        "decorated.py": function("g", decorated=True),
        # A method counts, and a function nested in it on its own too.
        "klass.py": "class C:\n    def m(self):\n" + textwrap.indent(function("inner"), " " * 8) + "        return 0\n",
        "long.py": "x = 0\n" * (MAX_MODULE_LINES + 1),
        "exact.py": "x = 0\n" * MAX_MODULE_LINES,
    }
    for name, text in files.items():
        (pkg / name).write_text(text, encoding="utf-8")
    assert long_modules(tmp_path) == [f"pkg/long.py:1: {MAX_MODULE_LINES + 1} lines"]
    assert long_functions(tmp_path) == [
        "pkg/decorated.py:1: g 81 lines",
        "pkg/klass.py:2: C.m 82 lines",
    ]
    assert long_functions(tmp_path, limit=79) == [
        "pkg/decorated.py:1: g 81 lines",
        "pkg/klass.py:2: C.m 82 lines",
        "pkg/klass.py:3: C.m.inner 80 lines",
        "pkg/short.py:1: f 80 lines",
    ]
