"""Two rules on the source, read with ``ast``:

- an import of a ``qdgset`` module made inside a function says why it is there: a ``#`` comment on
  the import itself, or on the nearest non-blank line above it that is not an import of the same
  contiguous block of imports (a comment above a block, or on one of its earlier imports, counts
  for the rest of the block). Most are ``# lazy: see the module docstring``: every CLI and bench
  module is imported to build ``qdgset``'s parser, so heavy imports wait for the handler;
- no function of ``qdgset.pipeline``, ``qdgset.cli``, ``qdgset.bench`` or ``qdgset.dataset`` is
  longer than :data:`MAX_FUNCTION_LINES` lines (from ``def`` to its last line).
"""

from __future__ import annotations

import ast
import io
import tokenize
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "src" / "qdgset"
#: Longest function allowed in :data:`SHORT_PACKAGES`, counted from its ``def`` line to its last line.
MAX_FUNCTION_LINES = 80
SHORT_PACKAGES = ("pipeline", "cli", "bench", "dataset")

_FUNCS = (ast.FunctionDef, ast.AsyncFunctionDef)
_IMPORTS = (ast.Import, ast.ImportFrom)


def _files() -> list[Path]:
    return sorted(PKG.rglob("*.py"))


def _rel(path: Path) -> str:
    return str(path.relative_to(PKG.parents[1]))


def _comment_lines(src: str) -> set[int]:
    """Line numbers holding a ``#`` comment (tokens: never a ``#`` inside a string)."""
    return {tok.start[0] for tok in tokenize.generate_tokens(io.StringIO(src).readline) if tok.type == tokenize.COMMENT}


def _imports_qdgset(node: ast.stmt) -> bool:
    if isinstance(node, ast.ImportFrom):
        mod = node.module or ""
        return node.level > 0 or mod == "qdgset" or mod.startswith("qdgset.")
    return any(a.name == "qdgset" or a.name.startswith("qdgset.") for a in node.names)


def _bodies(node: ast.AST):
    """The statement lists directly under ``node`` (bodies, else and finally branches, handlers, cases)."""
    for field in ("body", "orelse", "finalbody"):
        stmts = getattr(node, field, None)
        if isinstance(stmts, list) and stmts and isinstance(stmts[0], ast.stmt):
            yield stmts
    for h in getattr(node, "handlers", ()) or ():
        yield h.body
    for c in getattr(node, "cases", ()) or ():
        yield c.body


def _function_imports(tree: ast.Module):
    """(import statement, the run of consecutive import statements it belongs to) for every import
    made inside a function, at any depth."""
    out = []

    def walk(stmts: list[ast.stmt], in_func: bool) -> None:
        run: list[ast.stmt] = []
        for st in stmts:
            if isinstance(st, _IMPORTS):
                run = [*run, st]
                if in_func:
                    out.append((st, run))
                continue
            run = []
            inner = in_func or isinstance(st, _FUNCS)
            for body in _bodies(st):
                walk(body, inner)

    walk(tree.body, False)
    return out


def _explained(node: ast.stmt, block: list[ast.stmt], lines: list[str], comments: set[int]) -> bool:
    if any(n in comments for n in range(node.lineno, node.end_lineno + 1)):
        return True
    block_lines = {n for st in block for n in range(st.lineno, st.end_lineno + 1)}
    n = node.lineno - 1
    while n >= 1:
        if n in comments:
            return True
        if lines[n - 1].strip() and n not in block_lines:
            return False  # the nearest line above the block carries no comment
        n -= 1
    return False


def unexplained_imports() -> list[str]:
    """``path:line module`` of each in-function qdgset import without a comment saying why."""
    bad = []
    for path in _files():
        src = path.read_text(encoding="utf-8")
        lines = src.splitlines()
        comments = _comment_lines(src)
        for node, block in _function_imports(ast.parse(src, filename=str(path))):
            if _imports_qdgset(node) and not _explained(node, block, lines, comments):
                what = node.module if isinstance(node, ast.ImportFrom) else ", ".join(a.name for a in node.names)
                bad.append(f"{_rel(path)}:{node.lineno} {'.' * getattr(node, 'level', 0)}{what}")
    return bad


def long_functions() -> list[str]:
    """``path:line name (n lines)`` of each function of :data:`SHORT_PACKAGES` over the limit."""
    bad = []
    for package in SHORT_PACKAGES:
        for path in sorted((PKG / package).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    n = node.end_lineno - node.lineno + 1
                    if n > MAX_FUNCTION_LINES:
                        bad.append(f"{_rel(path)}:{node.lineno} {node.name} ({n} lines)")
    return bad


def test_every_import_inside_a_function_says_why():
    bad = unexplained_imports()
    assert not bad, ("qdgset imports inside functions with no comment saying why (e.g. '# lazy: see the module "
                     "docstring', or move them to the top):\n" + "\n".join(bad))


def test_no_long_function():
    bad = long_functions()
    assert not bad, f"functions longer than {MAX_FUNCTION_LINES} lines:\n" + "\n".join(bad)


def test_the_check_reads_comments_as_documented():
    src = (
        "def f():\n"
        "    import os\n"
        "    from qdgset import errors  # lazy\n"
        "    from qdgset import paths\n"
        "\n"
        "    from qdgset import util\n"
        "    x = 1\n"
        "    from qdgset import atomic\n"
        "\n"
        "def g():\n"
        "    # lazy: see the module docstring\n"
        "    from qdgset import errors\n"
        "    try:  # here: an optional extra\n"
        "        from qdgset.sim import pybullet_engine\n"
        "    except ImportError:\n"
        "        s = '# not a comment'\n"
        "        from qdgset import progress\n"
        "\n"
        "from qdgset import errors\n"
    )
    tree = ast.parse(src)
    lines, comments = src.splitlines(), _comment_lines(src)
    found = {node.lineno: _explained(node, block, lines, comments)
             for node, block in _function_imports(tree) if _imports_qdgset(node)}
    assert found == {3: True, 4: True, 6: True, 8: False, 12: True, 14: True, 17: False}
