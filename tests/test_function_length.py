"""No function of a2data or a2train runs over :data:`MAX_LINES` lines.

A longer function decides several things at once; split it by what each part decides
(the build's ``_build`` plans, resumes, runs and records in functions of their own). The
count is the function's whole span in the source, docstring, comments and nested
functions included, read with :mod:`ast`.
"""

from __future__ import annotations

import ast
from pathlib import Path

import a2data
import a2train

MAX_LINES = 100


def long_functions(source: str, name: str, limit: int = MAX_LINES) -> list[str]:
    """``name:line function (n lines)`` for every function or method of ``source`` longer than ``limit``."""
    found = []
    for node in ast.walk(ast.parse(source, name)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            lines = node.end_lineno - node.lineno + 1
            if lines > limit:
                found.append(f"{name}:{node.lineno} {node.name} ({lines} lines)")
    return found


def test_no_function_is_over_the_limit():
    found = []
    for package in (a2data, a2train):
        root = Path(package.__file__).parent
        for path in sorted(root.rglob("*.py")):
            found += long_functions(path.read_text(), str(path.relative_to(root.parent)))
    assert not found, f"functions over {MAX_LINES} lines: " + "; ".join(found)


def test_long_functions_counts_the_whole_span():
    body = "".join(f"    x{i} = {i}\n" for i in range(3))
    source = f"def f():\n    '''doc'''\n{body}\nclass C:\n    def g(self):\n        def inner():\n            pass\n"
    assert long_functions(source, "m.py", limit=4) == ["m.py:1 f (5 lines)"]
    assert long_functions(source, "m.py", limit=2) == ["m.py:1 f (5 lines)", "m.py:8 g (3 lines)"]
    assert long_functions("", "empty.py") == []
