"""The package's import structure: layers, no cycles, no hidden imports, no private names.

The rules (README, "Architecture"): every module belongs to a layer; a module imports only from
its own layer or a lower one; there is no import cycle between modules; imports of the package's
own modules stand at the top of a module (not inside a function, class or ``if``/``try``, and
not after the first ``def``/``class``), because a late import is how a cycle is hidden; the top
layer (``cli``) may import lazily to keep ``--help`` fast, since nothing imports it; and no
``_private`` name is imported from, or reached into, another file (modules named ``_x`` are
private to their own sub-package).

The checks read the source with :mod:`ast` only (nothing is imported), so they also hold for
code paths that the other tests do not run. Each failure names the file and line.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PKG = "quacamfm"

#: top-level module or sub-package of ``quacamfm`` -> layer (lowest first)
LAYERS: dict[str, int] = {
    "": 0,  # quacamfm/__init__.py
    "utils": 0,
    "outputs": 0,
    "extras": 0,
    "geometry": 0,
    "flow": 1,
    "io": 1,
    "configs": 1,
    "data": 2,
    "models": 2,
    "viz": 2,
    "matching": 2,
    "inference": 3,
    "sfm": 3,
    "methods": 4,
    "training": 5,
    "evaluation": 5,
    "app": 6,
    "cli": 7,
    "__main__": 7,
}
LAZY_LAYER = 7  # the layer that may import lazily (nothing imports it)


@dataclass(frozen=True)
class Import:
    source: str  # importing module
    target: str  # imported quacamfm module
    names: tuple[str, ...]  # names taken from it (``from target import a, b``)
    line: int
    top: bool  # a top-level statement before the first def/class

    def where(self, modules: dict[str, Path], root: Path) -> str:
        return f"{modules[self.source].relative_to(root)}:{self.line}"


def module_map(src: Path = SRC, pkg: str = PKG) -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package."""
    out = {}
    for p in sorted((src / pkg).rglob("*.py")):
        rel = p.relative_to(src).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        out[".".join(parts)] = p
    return out


def _resolve(mod: str, path: Path, node: ast.ImportFrom | ast.Import,
             modules: dict[str, Path]) -> list[tuple[str, tuple[str, ...]]]:
    """``[(target module, names taken from it)]`` of one import statement, package modules
    only; ``from pkg import submodule`` yields the sub-module itself."""
    if isinstance(node, ast.Import):
        return [(a.name, ()) for a in node.names if a.name in modules]
    if node.level:
        base = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        parts = base.split(".")
        parts = parts[: len(parts) - node.level + 1]
        target = ".".join(parts + ([node.module] if node.module else []))
    else:
        target = node.module or ""
    if target not in modules:
        return []
    out = [(target, tuple(a.name for a in node.names if f"{target}.{a.name}" not in modules))]
    out += [(f"{target}.{a.name}", ()) for a in node.names if f"{target}.{a.name}" in modules]
    return out


def read_imports(modules: dict[str, Path]) -> list[Import]:
    imports = []
    for mod, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        top_level: set[int] = set()
        for stmt in tree.body:
            if isinstance(stmt, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                break
            if isinstance(stmt, ast.Import | ast.ImportFrom):
                top_level.add(id(stmt))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                for target, names in _resolve(mod, path, node, modules):
                    if target != mod:
                        imports.append(Import(mod, target, names, node.lineno,
                                              id(node) in top_level))
    return imports


def layer_of(module: str) -> tuple[str, int | None]:
    parts = module.split(".")
    key = parts[1] if len(parts) > 1 else ""
    return key, LAYERS.get(key)


def find_cycles(modules: dict[str, Path], imports: list[Import]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for imp in imports:
        graph[imp.source].add(imp.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    sccs: list[list[str]] = []
    counter = [0]
    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                sccs.append(sorted(comp))

    for m in sorted(graph):
        if m not in index:
            visit(m)
    return sccs


def private_attribute_uses(modules: dict[str, Path], root: Path) -> list[str]:
    """``alias._name`` where ``alias`` is a package module bound by an import in the file."""
    found = []
    for mod, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        aliases: dict[str, str] = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                for target, _ in _resolve(mod, path, node, modules):
                    for a in node.names:
                        if target.endswith("." + a.name) or target == a.name:
                            aliases[a.asname or a.name.split(".")[-1]] = target
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                found.append(f"{path.relative_to(root)}:{node.lineno}: "
                             f"{node.value.id}.{node.attr} reaches into {aliases[node.value.id]}")
    return found


def check_package(src: Path = SRC, pkg: str = PKG) -> list[str]:
    """Every violation of the rules in the module docstring, one line each."""
    modules = module_map(src, pkg)
    imports = read_imports(modules)
    problems = []
    for m in modules:
        key, layer = layer_of(m)
        if layer is None:
            problems.append(f"{modules[m].relative_to(src.parent)}: '{pkg}.{key}' has no layer "
                            "in tests/test_architecture.py LAYERS (give it one)")
    for imp in imports:
        (skey, slayer), (tkey, tlayer) = layer_of(imp.source), layer_of(imp.target)
        if slayer is None or tlayer is None:
            continue
        at = imp.where(modules, src.parent)
        if tlayer > slayer:
            problems.append(f"{at}: {imp.source} (layer {slayer}, {skey or pkg}) "
                            f"imports {imp.target} (layer {tlayer}, {tkey}), a higher layer")
        if not imp.top and slayer < LAZY_LAYER:
            problems.append(f"{at}: {imp.source} imports {imp.target} inside a "
                            "function/block or after the first def/class (move it to the top)")
        private = [n for n in imp.names if n.startswith("_") and not n.startswith("__")]
        if private:
            problems.append(f"{at}: {imp.source} imports private "
                            f"{', '.join(private)} from {imp.target}")
        tail = imp.target.rsplit(".", 1)[-1]
        if tail.startswith("_") and not tail.startswith("__"):
            parent = imp.target.rsplit(".", 1)[0]
            if not (imp.source == parent or imp.source.startswith(parent + ".")):
                problems.append(f"{at}: {imp.source} imports {imp.target}, "
                                f"private to {parent}")
    for comp in find_cycles(modules, imports):
        lines = [imp.where(modules, src.parent) for imp in imports
                 if imp.source in comp and imp.target in comp]
        problems.append(f"import cycle of {len(comp)}: {', '.join(comp)} (imports at "
                        f"{', '.join(lines)})")
    problems += private_attribute_uses(modules, src.parent)
    return problems


def test_package_layers_cycles_and_private_names():
    problems = check_package()
    assert not problems, "architecture rules broken:\n" + "\n".join(problems)


# ----------------------------------------------------------------- the checker itself
def _write(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = root / "pkgx" / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root


@pytest.fixture
def toy(tmp_path, monkeypatch):
    layers = {"": 0, "geometry": 0, "models": 2, "methods": 4, "cli": 7}
    monkeypatch.setattr(sys.modules[__name__], "LAYERS", layers)
    return tmp_path


def test_checker_accepts_a_clean_package(toy):
    _write(toy, {"__init__.py": "", "geometry/__init__.py": "", "geometry/a.py": "X = 1\n",
                 "models/__init__.py": "", "models/m.py": "from pkgx.geometry.a import X\n",
                 "methods/__init__.py": "from . import q\n", "methods/q.py": "",
                 "cli/__init__.py": "", "cli/c.py": "def f():\n    from pkgx.methods import q\n"})
    assert check_package(toy, "pkgx") == []


@pytest.mark.parametrize("files,needle", [
    ({"geometry/a.py": "from pkgx.models.m import Y\n", "models/m.py": "Y = 1\n"},
     "a higher layer"),
    ({"models/m.py": "def f():\n    from pkgx.geometry.a import X\n", "geometry/a.py": "X=1\n"},
     "inside a function"),
    ({"models/m.py": "def f():\n    pass\n\nfrom pkgx.geometry.a import X  # noqa: E402\n",
      "geometry/a.py": "X = 1\n"}, "after the first def"),
    ({"models/m.py": "from pkgx.geometry.a import _hidden\n", "geometry/a.py": "_hidden=1\n"},
     "imports private _hidden"),
    ({"models/m.py": "import pkgx.geometry.a as a\nY = a._hidden\n",
      "geometry/a.py": "_hidden = 1\n"}, "reaches into"),
    ({"models/m.py": "from pkgx.geometry import _util\n", "geometry/_util.py": ""},
     "private to pkgx.geometry"),
    ({"models/m.py": "from pkgx.models.n import A\nB = 1\n",
      "models/n.py": "from pkgx.models.m import B\nA = 1\n"}, "import cycle of 2"),
    ({"newpart/__init__.py": ""}, "has no layer"),
])
def test_checker_finds_each_kind_of_violation(toy, files, needle):
    base = {"__init__.py": "", "geometry/__init__.py": "", "models/__init__.py": ""}
    _write(toy, base | files)
    problems = check_package(toy, "pkgx")
    assert any(needle in p for p in problems), problems
    assert all("pkgx" in p for p in problems)
