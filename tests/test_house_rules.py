"""The house rules on every product file: at most 400 lines a module, 60 lines a function.

ruff enforces the statement count and the branching (`PLR0915`, `C901` in pyproject.toml); these
two checks hold the line counts that a reader meets, docstrings included.
"""

from __future__ import annotations

import ast
from pathlib import Path

from conftest import REPO

PRODUCT = ("runtime", "vista_edge", "export")
MAX_FILE_LINES = 400
MAX_FUNCTION_LINES = 60


def product_files() -> list[Path]:
    return sorted(path for package in PRODUCT for path in (REPO / package).rglob("*.py"))


def test_the_product_has_files_to_check() -> None:
    assert len(product_files()) > 100


def test_no_product_module_is_over_400_lines() -> None:
    long = {
        str(p.relative_to(REPO)): n for p in product_files() if (n := len(p.read_text().splitlines())) > MAX_FILE_LINES
    }
    assert not long, f"split these modules by job: {long}"


def test_no_product_function_is_over_60_lines() -> None:
    long = {}
    for path in product_files():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long[f"{path.relative_to(REPO)}:{node.lineno} {node.name}"] = lines
    assert not long, f"split these functions: {long}"
