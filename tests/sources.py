"""What the layout tests share: the package's source files parsed into syntax trees.

CPython 3.11 before 3.11.8 keeps the AST constructor's recursion depth per interpreter, not per
thread, so an ``ast.parse`` that coincides with another thread's (e.g. ``traceback`` placing its
carets while a campaign's worker thread logs an error) can fail with ``SystemError: AST constructor
recursion depth mismatch`` (python/cpython#106905).  The source is fine; :func:`parse` parses it
again."""
from __future__ import annotations

import ast
from pathlib import Path

__all__ = ["parse"]


def parse(source: str | Path, attempts: int = 5) -> ast.Module:
    """The syntax tree of ``source`` (a path or the text), retried on CPython#106905's error only."""
    text = source.read_text() if isinstance(source, Path) else source
    for k in range(attempts):
        try:
            return ast.parse(text)
        except SystemError as exc:                 # only that interpreter bug; anything else is real
            if "recursion depth mismatch" not in str(exc) or k == attempts - 1:
                raise
    raise AssertionError("unreachable")
