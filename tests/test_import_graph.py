"""The contract at the bottom (issue 25): the package's import graph has no loops and no upward edges.

Every module of the installed package is parsed with `ast` (pyproject's `package-dir` says which folder is
which package: `converters/` is `samllm.converters`, `cli/` is `samllm.cli`, ...), and every import counts:
module level, function level (the lazy ones), `TYPE_CHECKING` blocks and `importlib.import_module("...")`
with a literal name. An import names the module it reaches (`from samllm.store import atomic_write` reaches
the package `samllm.store`; `from samllm.store.atomic import atomic_write` reaches `samllm.store.atomic`);
the parent packages Python runs on the way are not counted, or every module would reach `samllm/__init__`.

`LAYERS` is the architecture, bottom first (docs/architecture.md, "Layers", says why each module sits where
it does): a module may import its own layer and the ones below, never one above.
"""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Bottom first. A module's layer is the one of the longest prefix listed (a package name covers its
# submodules; the top-level package, a name without a dot, only itself, so a new module of samllm/ is
# refused until it is given a layer here).
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "base",
        (
            "samllm.version",
            "samllm.errors",
            "samllm.vocab",
            "samllm.jsontext",
            "samllm.json_rows",
            "samllm.log",
            "samllm.progress",
            "samllm.extras",
            "samllm.timegrid",
            "samllm.trajectory",
            "samllm.sam",
            "samllm.adapters",
        ),
    ),
    (
        "schema",
        (
            "samllm.schemas",
            "samllm.schema",
            "samllm.lanes",
            "samllm.recording",
            "samllm.validate",
            "samllm.source_api",
            "samllm.store",
            "samllm.foxglove",
            "samllm.layout",
        ),
    ),
    ("converters", ("samllm.converters",)),
    (
        "sources",
        ("samllm.sources", "samllm.info", "samllm.embedded_sample", "samllm.simulate", "samllm.synthetic"),
    ),
    ("samples", ("samllm.samples",)),
    ("stats", ("samllm.stats",)),
    ("prompts", ("samllm.prompts",)),
    ("dataset", ("samllm.dataset", "samllm.converters.lcllm")),
    ("models", ("samllm.models",)),
    ("finetune", ("samllm.finetune",)),
    ("predictors", ("samllm.predictors",)),
    ("evaluate", ("samllm.evaluate", "samllm.results")),
    ("replay", ("samllm.replay",)),
    ("engine", ("samllm.engine",)),
    ("facade", ("samllm",)),
    ("cli", ("samllm.cli", "samllm.__main__")),
)


@dataclass(frozen=True)
class Edge:
    """One import: `src` (a module) reaches `dst` (a module of the package) at `path:line`."""

    src: str
    dst: str
    path: str
    line: int

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.src} -> {self.dst}"


def package_dirs(root: Path) -> dict[str, Path]:
    """pyproject's `[tool.setuptools] package-dir`: package name -> folder (the modules' source)."""
    with open(root / "pyproject.toml", "rb") as f:
        mapping = tomllib.load(f)["tool"]["setuptools"]["package-dir"]
    return {pkg: root / folder for pkg, folder in mapping.items()}


def module_files(dirs: dict[str, Path]) -> dict[str, Path]:
    """Every module of the packages -> its file. A folder mapped to a package of its own (`converters/` in
    `samllm.converters`) is that package's, not its parent's."""
    owned = {d.resolve() for d in dirs.values()}
    out: dict[str, Path] = {}
    for pkg, folder in dirs.items():
        for path in sorted(folder.rglob("*.py")):
            rel = path.relative_to(folder)
            if any((folder / p).resolve() in owned - {folder.resolve()} for p in rel.parents if p.parts):
                continue  # under a folder that is another package's
            parts = list(rel.with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            if any(not p.isidentifier() for p in parts):
                continue  # not importable (a script or fixture beside the package)
            out[".".join([pkg, *parts])] = path
    return out


#: A "package.module:attribute" reference, the form lazy command tables and entry points name code in.
_REF = re.compile(r"^samllm(\.[A-Za-z_]\w*)+:[A-Za-z_]\w*$")


def _import_module_name(node: ast.Call) -> str | None:
    """The literal name of an `importlib.import_module("...")` / `import_module("...")` call, else None."""
    func = node.func
    name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
    if name != "import_module" or not node.args:
        return None
    arg = node.args[0]
    return arg.value if isinstance(arg, ast.Constant) and isinstance(arg.value, str) else None


def _resolve(module: str, is_package: bool, target: str | None, level: int) -> str:
    """The absolute name of `from <level dots><target> import ...` written in `module`."""
    if level == 0:
        return target or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def imported_names(module: str, path: Path) -> list[tuple[str, int]]:
    """Every module name `module` imports (each `from x import y` yields `x.y` and `x`), with its line."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    out: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(module, is_package, node.module, node.level)
            out += [(f"{base}.{alias.name}" if base else alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.Call) and (name := _import_module_name(node)):
            out.append((name, node.lineno))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and _REF.match(node.value):
            out.append((node.value.partition(":")[0], node.lineno))  # "samllm.x:attr", imported lazily
    return out


def import_edges(files: dict[str, Path], root: Path) -> list[Edge]:
    """The edges between the package's modules: each imported name mapped to the longest known module
    that is it or a prefix of it (`from samllm.store import atomic_write` -> `samllm.store`)."""
    edges: set[Edge] = set()
    for module, path in files.items():
        for name, line in imported_names(module, path):
            parts = name.split(".")
            target = next(
                (".".join(parts[:n]) for n in range(len(parts), 0, -1) if ".".join(parts[:n]) in files), None
            )
            if target is None:
                continue
            rel = path.relative_to(root).as_posix() if path.is_relative_to(root) else str(path)
            # the packages Python runs on the way, where the importer is outside them (inside, the package
            # is the one being initialised: its __init__ importing its own modules is no loop)
            tparts = target.split(".")
            for n in range(1, len(tparts) + 1):
                reached = ".".join(tparts[:n])
                inside = module == reached or module.startswith(reached + ".")
                if reached in files and (reached == target or not inside) and reached != module:
                    edges.add(Edge(module, reached, rel, line))
    return sorted(edges, key=lambda e: (e.path, e.line, e.dst))


def layer_of(module: str, layers: tuple[tuple[str, tuple[str, ...]], ...]) -> int | None:
    """The index of `module`'s layer (the longest listed prefix wins; a top-level name covers only itself),
    None if no layer lists it."""
    best: tuple[int, int] | None = None
    for i, (_, prefixes) in enumerate(layers):
        for p in prefixes:
            covers = module == p or ("." in p and module.startswith(p + "."))
            if covers and (best is None or len(p) > best[0]):
                best = (len(p), i)
    return None if best is None else best[1]


def upward_edges(edges: list[Edge], layers: tuple[tuple[str, tuple[str, ...]], ...]) -> list[str]:
    """Each edge from a lower layer to a higher one, as `file:line: src (layer) -> dst (layer)`."""
    up = []
    for e in edges:
        a, b = layer_of(e.src, layers), layer_of(e.dst, layers)
        if a is not None and b is not None and b > a:
            up.append((e, layers[a][0], layers[b][0]))
    # one line per import: the module it names, not also the packages on the way to it
    deeper = {(e.path, e.line, e.dst.rpartition(".")[0]) for e, _, _ in up}
    return [
        f"{e.path}:{e.line}: {e.src} ({la}) -> {e.dst} ({lb})"
        for e, la, lb in up
        if (e.path, e.line, e.dst) not in deeper
    ]


def import_cycles(edges: list[Edge]) -> list[list[Edge]]:
    """One loop of edges per strongly connected component of more than one module (Tarjan's algorithm,
    iterative), each a closed path `a -> b -> ... -> a` through the component."""
    graph: dict[str, list[Edge]] = {}
    for e in edges:
        graph.setdefault(e.src, []).append(e)
        graph.setdefault(e.dst, [])
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[set[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, 0)]
        while work:
            node, i = work.pop()
            if i == 0:
                index[node] = low[node] = len(index)
                stack.append(node)
                on_stack.add(node)
            if i < len(graph[node]):
                work.append((node, i + 1))
                nxt = graph[node][i].dst
                if nxt not in index:
                    work.append((nxt, 0))
                elif nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
                continue
            if low[node] == index[node]:
                comp = set()
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    comp.add(top)
                    if top == node:
                        break
                if len(comp) > 1:
                    components.append(comp)
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
    return [_loop_in(comp, graph) for comp in components]


def _loop_in(comp: set[str], graph: dict[str, list[Edge]]) -> list[Edge]:
    """A shortest closed path from the component's first module back to itself (breadth first)."""
    start = min(comp)
    prev: dict[str, Edge] = {}
    frontier = [start]
    while frontier:
        nxt_frontier = []
        for node in frontier:
            for e in graph[node]:
                if e.dst not in comp:
                    continue
                if e.dst == start:
                    path = [e]
                    while path[0].src != start:
                        path.insert(0, prev[path[0].src])
                    return path
                if e.dst not in prev:
                    prev[e.dst] = e
                    nxt_frontier.append(e.dst)
        frontier = nxt_frontier
    raise AssertionError(f"no loop in component {sorted(comp)}")


def check(root: Path, layers: tuple[tuple[str, tuple[str, ...]], ...]) -> list[str]:
    """Every violation of the contract in the package under `root`: loops, upward edges and modules that
    no layer lists, each naming the file and line of the import."""
    files = module_files(package_dirs(root))
    edges = import_edges(files, root)
    problems = [
        f"no layer for {m} ({files[m].relative_to(root)})" for m in files if layer_of(m, layers) is None
    ]
    for loop in import_cycles(edges):
        problems.append("import loop: " + " ; ".join(str(e) for e in loop))
    problems += ["upward import: " + u for u in upward_edges(edges, layers)]
    return problems


def test_package_has_no_loops_and_no_upward_imports():
    problems = check(ROOT, LAYERS)
    assert not problems, f"{len(problems)} import-graph violation(s):\n" + "\n".join(problems)


def test_the_graph_is_real():
    # the checker sees the package it checks: known edges, the lazy ones included
    files = module_files(package_dirs(ROOT))
    assert files["samllm.converters.highd"] == ROOT / "converters" / "highd.py"
    assert files["samllm.cli.main"] == ROOT / "cli" / "main.py"
    assert "samllm.converters" not in {m for m in files if files[m].parent == ROOT / "samllm"}
    edges = {(e.src, e.dst) for e in import_edges(files, ROOT)}
    assert ("samllm.cli.main", "samllm.cli.convert_cmd") in edges  # a "module:attribute" string
    assert ("samllm.replay.run", "samllm.store.mcap_face") in edges
    assert ("samllm", "samllm.results") in edges  # the lazy import in samllm.__getattr__
    assert len(files) > 150 and len(edges) > 500


# --- the checker on a tiny fake package, so the test above can fail ---


def _fake(tmp_path: Path, files: dict[str, str]) -> Path:
    (tmp_path / "pyproject.toml").write_text(
        '[tool.setuptools]\npackage-dir = { "pkg" = "pkg", "pkg.plug" = "plug" }\n', encoding="utf-8"
    )
    for rel, text in {"pkg/__init__.py": "", "plug/__init__.py": "", **files}.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text, encoding="utf-8")
    return tmp_path


FAKE_LAYERS = (("low", ("pkg.low",)), ("plug", ("pkg.plug",)), ("high", ("pkg.high", "pkg")))


def test_checker_passes_a_clean_package(tmp_path):
    root = _fake(
        tmp_path,
        {
            "pkg/low.py": "import os\n",
            "plug/a.py": "from pkg.low import x\nfrom . import b\n",
            "plug/b.py": "from ..low import y\n",
            "pkg/high.py": "import pkg.plug.a\n\ndef f():\n    from pkg import low\n",
        },
    )
    assert check(root, FAKE_LAYERS) == []


def test_checker_names_an_upward_lazy_import(tmp_path):
    root = _fake(tmp_path, {"pkg/low.py": "def f():\n    from pkg.plug.a import g\n", "plug/a.py": ""})
    assert check(root, FAKE_LAYERS) == ["upward import: pkg/low.py:2: pkg.low (low) -> pkg.plug.a (plug)"]


def test_checker_names_an_import_module_string(tmp_path):
    root = _fake(
        tmp_path,
        {"pkg/low.py": "import importlib\nm = importlib.import_module('pkg.high')\n", "pkg/high.py": ""},
    )
    assert check(root, FAKE_LAYERS) == ["upward import: pkg/low.py:2: pkg.low (low) -> pkg.high (high)"]


def test_checker_reports_a_loop_with_its_edges(tmp_path):
    root = _fake(
        tmp_path,
        {
            "plug/a.py": "from .b import x\n",
            "plug/b.py": "import os\n\n\ndef f():\n    from pkg.plug import c\n",
            "plug/c.py": "from pkg.plug.a import y\n",
        },
    )
    assert check(root, FAKE_LAYERS) == [
        "import loop: plug/a.py:1: pkg.plug.a -> pkg.plug.b ; plug/b.py:5: pkg.plug.b -> pkg.plug.c ; "
        "plug/c.py:1: pkg.plug.c -> pkg.plug.a"
    ]


def test_checker_reports_a_module_without_layer(tmp_path):
    root = _fake(tmp_path, {"pkg/low.py": ""})
    assert check(root, (("low", ("pkg.low",)),)) == [
        "no layer for pkg (pkg/__init__.py)",
        "no layer for pkg.plug (plug/__init__.py)",
    ]


if __name__ == "__main__":  # a report of the package's violations, for the developer fixing them
    print("\n".join(check(ROOT, LAYERS)) or "clean")
    sys.exit(0)
