"""The size rules of the project, checked: no module of converters/, labelgen/, dedge_data/ or
training/ over 500 lines, no function or method over 60 (from its ``def`` line to its last line,
docstring included, decorators not), so a file or function that grows past them fails the suite
with its name and length."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("converters", "labelgen", "dedge_data", "training")
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 60

# The violations known when the rule was added, in files other people were rewriting then; the
# lead shrinks this list as they are fixed (test_the_allow_list_holds_only_current_violations
# fails on an entry that no longer violates, so the list can only shrink). Module entries are
# paths, function entries path::qualified.name.
ALLOWED: frozenset[str] = frozenset()


def _functions(tree: ast.AST, prefix: str = "") -> list[tuple[str, int]]:
    """(qualified name, lines) of every function and method in ``tree``, nested ones included."""
    found = []
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            name = f"{prefix}{node.name}"
            found.append((name, node.end_lineno - node.lineno + 1))
            found += _functions(node, f"{name}.")
        elif isinstance(node, ast.ClassDef):
            found += _functions(node, f"{prefix}{node.name}.")
        else:
            found += _functions(node, prefix)
    return found


def violations(path: Path, text: str) -> dict[str, int]:
    """What in one module breaks the rules: the module (its line count) and each function that
    does (its length), named as in ALLOWED."""
    found = {}
    lines = len(text.splitlines())
    if lines > MAX_MODULE_LINES:
        found[path.as_posix()] = lines
    for name, length in _functions(ast.parse(text, filename=str(path))):
        if length > MAX_FUNCTION_LINES:
            found[f"{path.as_posix()}::{name}"] = length
    return found


@functools.cache  # parsed once for both tests
def project_violations() -> dict[str, int]:
    found = {}
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            found.update(violations(path.relative_to(REPO), path.read_text(encoding="utf-8")))
    return found


def test_the_measure_counts_module_lines_and_each_function_from_def_to_last_line() -> None:
    def body(indent: int) -> str:  # 59 lines: with its def line, a function of 60 (allowed)
        return "\n".join(f"{' ' * indent}x{i} = {i}" for i in range(59))

    source = (f"def fits():\n{body(4)}\n\n"
              f"class Holder:\n    @staticmethod\n    def method():\n{body(8)}\n"
              f"        def inner():\n{body(12)}\n            y = 2\n")
    found = violations(Path("pkg/mod.py"), source)
    # method: def + 59 + inner (def + 59 + 1) = 121 lines; inner: 61; fits: 60, not listed
    assert found == {"pkg/mod.py::Holder.method": 121, "pkg/mod.py::Holder.method.inner": 61}
    assert violations(Path("pkg/long.py"), "x = 1\n" * 501) == {"pkg/long.py": 501}
    assert violations(Path("pkg/long.py"), "x = 1\n" * 500) == {}


def test_no_module_over_500_lines_and_no_function_over_60_outside_the_allow_list() -> None:
    new = {name: length for name, length in project_violations().items()
           if name not in ALLOWED}
    assert new == {}, "over the size limits (split them): " + ", ".join(
        f"{name} ({length} lines)" for name, length in sorted(new.items()))


def test_the_allow_list_holds_only_current_violations() -> None:
    fixed = sorted(ALLOWED - set(project_violations()))
    assert fixed == [], f"within the limits now, remove from ALLOWED: {', '.join(fixed)}"
