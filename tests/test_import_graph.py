"""No import circles in a2data and a2train, and a2data never imports a2train.

The graph is read from the source with :mod:`ast`, not from what an import run happens to
load, so an import that only runs on some path counts as much as one that always runs.

What counts as an edge ``A → B`` (A and B modules of the two packages):

* every ``import B`` and ``from B import name`` statement in A, wherever it stands: at the
  top of the module, inside a function or method (a lazy import hides a circle from
  Python, not from a reader), under ``if TYPE_CHECKING:`` (an annotation that names B is
  a dependency on B), inside ``try``;
* ``from P import name`` is an edge to ``P.name`` when that is a module, else to ``P``;
  relative imports are resolved against A's package.

What does not:

* an import of one of A's own ancestor packages (``import a2data`` in
  ``a2data.shards``, to read ``a2data.__version__``): Python has run that package's
  ``__init__`` before A's first line, so the import reads a finished module and adds no
  order of its own; counting it would tie every module a package's ``__init__`` imports
  lazily (``a2data.open_dataset``) into one circle with the root;
* the package a module lives in is not implied either: ``from .model import Scene`` in
  ``a2data.scenes.procedural`` is an edge to ``a2data.scenes.model`` only;
* imports by computed name (``importlib.import_module`` in ``a2data.cli``, which loads
  its command modules: outward only).

A circle is a strongly connected component of more than one module; any circle fails the
test.
"""

from __future__ import annotations

import ast
from pathlib import Path

import a2data
import a2train

PACKAGES = (a2data, a2train)

def module_files() -> dict[str, Path]:
    """Dotted module name → source file, for every module of :data:`PACKAGES`."""
    modules = {}
    for package in PACKAGES:
        root = Path(package.__file__).parent
        for path in sorted(root.rglob("*.py")):
            parts = (package.__name__, *path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join(parts)] = path
    return modules


def _targets(node: ast.Import | ast.ImportFrom, module: str, is_package: bool, modules) -> list[str]:
    """The modules of ``modules`` an import statement in ``module`` names."""
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        if node.level:
            package = module.split(".") if is_package else module.split(".")[:-1]
            base = ".".join(package[: len(package) - (node.level - 1)] + ([node.module] if node.module else []))
        else:
            base = node.module
        names = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names]
    found = []
    for name in names:
        while name not in modules and "." in name:  # `import a2data.scenes.model.x` style
            name = name.rsplit(".", 1)[0]
        if name in modules:
            found.append(name)
    return found


def module_edges(source: str, module: str, is_package: bool, modules) -> dict[str, int]:
    """{module of ``modules`` that ``source`` (the text of ``module``) imports: line of the
    first such import}, as the docstring counts."""
    edges: dict[str, int] = {}
    for node in ast.walk(ast.parse(source, module)):
        if not isinstance(node, (ast.Import, ast.ImportFrom)):
            continue
        for target in _targets(node, module, is_package, modules):
            if target == module or module.startswith(target + "."):  # itself, or an ancestor package
                continue
            edges.setdefault(target, node.lineno)
    return edges


def import_graph() -> dict[str, dict[str, int]]:
    """module → {imported module: line of the first such import}, for both packages."""
    modules = module_files()
    return {module: module_edges(path.read_text(), module, path.name == "__init__.py", modules)
            for module, path in modules.items()}


def circles(graph: dict[str, dict[str, int]]) -> list[frozenset[str]]:
    """The strongly connected components of ``graph`` with more than one module (Tarjan,
    iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(graph[start]))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(graph[child])))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.add(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(frozenset(component))
    return found


def loop_in(component: frozenset[str], graph) -> list[str]:
    """The shortest closed path through ``component``'s first module (breadth first), for
    the failure message."""
    start = min(component)
    came_from = {start: None}
    queue = [start]
    for node in queue:
        for target in sorted(t for t in graph[node] if t in component):
            if target == start:
                path = [node]
                while came_from[path[-1]] is not None:
                    path.append(came_from[path[-1]])
                return path[::-1] + [start]
            if target not in came_from:
                came_from[target] = node
                queue.append(target)
    raise AssertionError(f"{sorted(component)} is not strongly connected")


def describe(component: frozenset[str], graph) -> str:
    loop = loop_in(component, graph)
    return "; ".join(f"{a} (line {graph[a][b]}) → {b}" for a, b in zip(loop, loop[1:]))


def test_no_import_circles():
    graph = import_graph()
    found = circles(graph)
    assert not found, "import circles: " + " | ".join(describe(c, graph) for c in found)


def test_a2data_never_imports_a2train():
    graph = import_graph()
    upward = [f"{m} (line {line}) → {t}" for m, edges in graph.items() if m.split(".")[0] == "a2data"
              for t, line in edges.items() if t.split(".")[0] == "a2train"]
    assert not upward, "a2data imports a2train: " + "; ".join(upward)


def test_the_graph_sees_lazy_and_type_checking_imports():
    """The reading the docstring promises, on the kinds of import the circles were made of."""
    graph = import_graph()
    assert "a2data.lineofsight" in graph["a2data.navmap"]  # inside ClearanceField.trace
    assert "a2data.reader" in graph["a2data"]  # inside the package's __getattr__
    assert "a2train.vln.lexicon" in graph["a2train.vln.rules"]  # `from . import lexicon`
    assert "a2data" not in graph["a2data.shards"]  # its own root package


def test_an_annotation_only_import_is_an_edge():
    """``if TYPE_CHECKING:`` and function-level imports count (none stands in the tree today)."""
    source = ("from typing import TYPE_CHECKING\n"
              "if TYPE_CHECKING:\n"
              "    from a2train.finetune import FinetuneConfig\n"
              "def f():\n"
              "    from . import bc\n")
    modules = module_files()
    assert module_edges(source, "a2train.run", False, modules) == {"a2train.finetune": 3, "a2train.bc": 5}


def test_circles_finds_a_circle_and_its_loop():
    graph = {"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3, "d": 4}, "d": {}, "e": {"e": 5}}
    assert circles(graph) == [frozenset("abc")]
    assert describe(frozenset("abc"), graph) == "a (line 1) → b; b (line 2) → c; c (line 3) → a"
    assert circles({}) == []
