"""Which loop retrieval a run uses, and the record of it for summary.json / live_summary.json.

The official configs name `pretrains/ORBvoc.txt` (DBoW retrieval), and so do our presets. That
file ships with the official repository, not with vista-edge: when it is not there, the run
falls back to `TokenRetrieval` instead of failing, quietly (a first run from a fresh clone has no
such file), and records that it did. The CLI prints `fallback_warning` when the user's own YAML
names that path. Any other `vocab_path` is the user's own choice, so a missing one stays an
error. A relative path is taken from the working directory, as the official code does.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

from vista_edge.loops.retrieval import BowRetrieval, Retrieval, TokenRetrieval

OFFICIAL_VOCABULARY = "pretrains/ORBvoc.txt"


@dataclass(frozen=True)
class RetrievalRecord:
    """What ran: `dbow` (with the vocabulary file and its size), `tokens`, `none` (loop_closure off), or the
    class name of a retrieval the caller passed to `Slam`."""

    retrieval: str
    vocab_path: str | None  # as configured
    vocab_file: str | None = None  # the file loaded, absolute
    vocab_bytes: int | None = None
    fallback: str | None = None  # why the configured vocabulary was not used

    def to_json(self) -> dict:
        return asdict(self)


def choose_retrieval(vocab_path: str | None) -> tuple[Retrieval, RetrievalRecord]:
    """The retrieval `vocab_path` asks for; the official default path falls back to tokens when absent."""
    if not vocab_path:
        return TokenRetrieval(), RetrievalRecord("tokens", None)
    path = Path(vocab_path).expanduser().absolute()
    if not path.is_file() and vocab_path == OFFICIAL_VOCABULARY:
        return TokenRetrieval(), RetrievalRecord("tokens", vocab_path, fallback=f"{path} not found")
    retrieval = BowRetrieval.from_vocabulary(path)  # a missing or malformed file: one-line InputError
    return retrieval, RetrievalRecord("dbow", vocab_path, str(path), path.stat().st_size)


def official_vocabulary_missing(vocab_path: str | None) -> bool:
    """True when `vocab_path` is the official path and no file is there: the run will use token retrieval."""
    return vocab_path == OFFICIAL_VOCABULARY and not Path(vocab_path).expanduser().absolute().is_file()


def fallback_warning(vocab_path: str) -> str:
    """The one line for a user who named the official vocabulary that is not there."""
    path = Path(vocab_path).expanduser().absolute()
    return (
        f"vocab_path {vocab_path}: {path} not found, so loop retrieval uses the encoder tokens; for the "
        "official DBoW retrieval copy ORBvoc.txt from the official ViSTA-SLAM repository (pretrains/ORBvoc.txt) "
        "there, or train one with `vista-edge vocab build` and set vocab_path (null: tokens, no warning)"
    )
