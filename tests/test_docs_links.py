"""The README and docs/ as a reader follows them: every relative link reaches a file and, with `#`, a heading.

Anchors are GitHub's: a heading's text lower-cased, everything but letters, digits, `_`, `-` and
spaces dropped, spaces turned into `-`, and `-1`, `-2`, … on repeats.
"""

from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import unquote

import pytest
from conftest import REPO

README = REPO / "README.md"
DOCS = sorted((REPO / "docs").glob("*.md"))
MAX_README_LINES = 250
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^```.*?^```[^\n]*$", re.M | re.S)
INLINE_CODE = re.compile(r"`[^`\n]*`")
HEADING = re.compile(r"^(#{1,6})\s+(.+?)\s*#*\s*$", re.M)
# A path into this repository as the docs write it: `runtime/onnx/providers.py`, `tests/test_faults_*.py`.
TOP_FOLDERS = "runtime|vista_edge|export|benchmarks|tests|deploy|models|samples"
REPO_PATH = re.compile(rf"(?<![\w/.~-])(?:{TOP_FOLDERS})/[\w./*-]*[\w*/]")
# A Python name as the docs write it: `runtime.live.app`, `vista_edge.preprocess.crop_resize`.
DOTTED = re.compile(r"(?<![\w./])(?:runtime|vista_edge|export)(?:\.\w+)+")
FROM_IMPORT = re.compile(r"^from ((?:runtime|vista_edge|export)[\w.]*) import ([\w, ]+)$", re.M)


def prose(markdown: str) -> str:
    """The text outside code blocks and inline code, where links live."""
    return INLINE_CODE.sub("", FENCE.sub("", markdown))


def slug(heading: str) -> str:
    """GitHub's anchor for a heading's text (without the repeat suffix)."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(markdown: str) -> set[str]:
    """Every anchor the headings of a document make, repeats numbered as GitHub does."""
    seen: dict[str, int] = {}
    found = set()
    for _, text in HEADING.findall(FENCE.sub("", markdown)):
        base = slug(text)
        count = seen.get(base, 0)
        seen[base] = count + 1
        found.add(base if count == 0 else f"{base}-{count}")
    return found


def broken_links(document: Path) -> list[str]:
    """The relative links of a document that reach no file, or no heading of the file they name."""
    broken = []
    for target in LINK.findall(prose(document.read_text())):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto:: not ours to check here
            continue
        path, _, anchor = target.partition("#")
        linked = (document.parent / unquote(path)).resolve() if path else document
        if not linked.exists():
            broken.append(f"{target}: no file {linked}")
        elif anchor and (linked.suffix != ".md" or anchor not in anchors(linked.read_text())):
            broken.append(f"{target}: no heading #{anchor} in {linked.name}")
    return broken


@pytest.mark.parametrize("document", [README, *DOCS], ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_reaches_a_file_and_a_heading(document: Path) -> None:
    assert broken_links(document) == []


def missing_paths(markdown: str) -> list[str]:
    """The repository paths a document names (globs allowed) that match nothing in the checkout."""
    return sorted({path for path in REPO_PATH.findall(markdown) if not any(REPO.glob(path.rstrip("/")))})


def resolves(dotted: str) -> bool:
    """A module of this checkout, or one name that its file defines or imports."""
    parts = dotted.split(".")
    for end in range(len(parts), 0, -1):
        base = REPO.joinpath(*parts[:end])
        source = base.with_suffix(".py") if base.with_suffix(".py").is_file() else base / "__init__.py"
        if source.is_file():
            rest = parts[end:]
            return not rest or (len(rest) == 1 and re.search(rf"\b{rest[0]}\b", source.read_text()) is not None)
    return False


def missing_names(markdown: str) -> list[str]:
    """The dotted Python names in a document's inline code and `from … import` lines that the checkout lacks."""
    names = {name for span in INLINE_CODE.findall(markdown) for name in DOTTED.findall(span)}
    for module, imported in FROM_IMPORT.findall(markdown):
        names |= {f"{module}.{name.strip()}" for name in imported.split(",")}
    return sorted(name for name in names if not resolves(name))


@pytest.mark.parametrize("document", [README, *DOCS], ids=lambda p: str(p.relative_to(REPO)))
def test_every_python_name_a_document_gives_exists(document: Path) -> None:
    assert missing_names(document.read_text()) == []


def test_a_moved_or_renamed_python_name_is_caught() -> None:
    text = "`runtime.onnx.frontend.OnnxFrontend`, [export](export.md), `vista_edge.slam`, `runtime.frontend`,\n"
    text += "`runtime.onnx.frontend.Gone`\n```python\nfrom vista_edge.posegraph import LMParams, Gone2\n```\n"
    assert missing_names(text) == ["runtime.frontend", "runtime.onnx.frontend.Gone", "vista_edge.posegraph.Gone2"]


@pytest.mark.parametrize("document", [README, *DOCS], ids=lambda p: str(p.relative_to(REPO)))
def test_every_repository_path_a_document_names_exists(document: Path) -> None:
    """Code moves (runtime/ into stage packages) must take the docs along."""
    assert missing_paths(document.read_text()) == []


def test_a_moved_module_is_caught() -> None:
    text = "see `runtime/onnx/providers.py`, `tests/test_faults_*.py` and `runtime/providers.py` (gone)"
    assert missing_paths(text) == ["runtime/providers.py"]


def test_a_missing_file_and_a_missing_heading_are_caught(tmp_path: Path) -> None:
    headings = "# Where we differ from the official code, on purpose\n## Corrections and `reset_counter`\n"
    (tmp_path / "other.md").write_text(headings)
    page = tmp_path / "page.md"
    page.write_text(
        "# Title\n## Title\n[ok](other.md#where-we-differ-from-the-official-code-on-purpose) "
        "[ok](other.md#corrections-and-reset_counter) [ok](#title-1) [ok](https://example.com/x.md)\n"
        "[gone](missing.md) [no heading](other.md#nowhere) ![gone](images/none.png)\n"
        "```\n[not a link](inside-a-code-block.md)\n```\n`[not a link](inline-code.md)`\n"
    )
    assert [line.split(":")[0] for line in broken_links(page)] == [
        "missing.md",
        "other.md#nowhere",
        "images/none.png",
    ]


def test_the_readme_fits_a_first_read_and_links_every_docs_page() -> None:
    text = README.read_text()
    assert len(text.splitlines()) <= MAX_README_LINES
    linked = {(README.parent / path.partition("#")[0]).resolve() for path in LINK.findall(prose(text))}
    assert [page.name for page in DOCS if page.resolve() not in linked] == []


def test_the_contributor_command_stays_out_of_the_first_screen() -> None:
    """The long test command sits in Develop, after everything a new user reads first."""
    text = README.read_text()
    develop = text.index("\n## Develop\n")
    assert "ruff check" in text[develop:] and "ruff check" not in text[:develop]
