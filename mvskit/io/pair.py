"""``pair.txt``: the source views of every reference view.

Layout: line 1 holds N; then N blocks of two lines, the reference id and
``M id_1 score_1 ... id_M score_M`` (sources best first). Scores are informative only.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mvskit.io.errors import DataError, MissingFileError, read_text_file
from mvskit.io.output import atomic_write_text


@dataclass(frozen=True)
class ViewPair:
    """A reference view and its source views, best first.

    Unpacks like a ``(ref, sources)`` tuple: ``for ref, sources in read_pair(path)``.

    Attributes:
        ref: reference view id.
        sources: source view ids in the file's order.
        scores: the score written after each source.
        line: 1-based line of the reference id in the file it came from (0 if none).
    """

    ref: int
    sources: tuple[int, ...]
    scores: tuple[float, ...] = ()
    line: int = field(default=0, compare=False)

    def __iter__(self) -> Iterator[Any]:
        return iter((self.ref, list(self.sources)))

    def __getitem__(self, index: int) -> Any:
        return (self.ref, list(self.sources))[index]

    def __len__(self) -> int:
        return 2


def _int(token: str, path: Path, line: int, what: str) -> int:
    try:
        value = float(token)
    except ValueError:
        raise DataError(path, f"{what}: expected an integer view id, got {token!r}", line) from None
    if not value.is_integer() or value < 0:
        raise DataError(path, f"{what}: expected a non-negative integer, got {token!r}", line)
    return int(value)


def parse_pair(text: str, path: str | os.PathLike[str] = "<pair>") -> list[ViewPair]:
    """Parses the text of a pair file; see :func:`read_pair`."""
    path = Path(path)
    raw = text.splitlines()
    lines = [(n + 1, s) for n, s in enumerate(raw) if s.strip()]
    if not lines:
        raise DataError(path, "empty pair file (expected the number of views on line 1)")
    header_line, header = lines[0]
    count = _int(header.strip(), path, header_line, "number of views")
    pairs: list[ViewPair] = []
    seen: dict[int, int] = {}
    pos = 1
    for k in range(count):
        if pos + 1 >= len(lines):
            at = lines[pos][0] if pos < len(lines) else len(raw) + 1
            raise DataError(
                path,
                f"truncated pair file: the header announces {count} views but entry "
                f"{k + 1} is incomplete",
                at,
            )
        ref_line, ref_text = lines[pos]
        src_line, src_text = lines[pos + 1]
        pos += 2
        if len(ref_text.split()) != 1:
            raise DataError(
                path, f"expected one reference view id, got {ref_text.strip()!r}", ref_line
            )
        ref = _int(ref_text.strip(), path, ref_line, "reference view")
        if ref in seen:
            raise DataError(
                path, f"reference view {ref} is listed twice (also on line {seen[ref]})", ref_line
            )
        seen[ref] = ref_line
        tokens = src_text.split()
        num = _int(tokens[0], path, src_line, "number of source views")
        if len(tokens) != 1 + 2 * num:
            raise DataError(
                path,
                f"expected {num} source views as 'id score' pairs ({1 + 2 * num} numbers), "
                f"got {len(tokens)} numbers",
                src_line,
            )
        sources = tuple(_int(t, path, src_line, "source view") for t in tokens[1::2])
        try:
            scores = tuple(float(t) for t in tokens[2::2])
        except ValueError:
            raise DataError(path, "source view scores must be numbers", src_line) from None
        if ref in sources:
            raise DataError(path, f"view {ref} is listed as its own source", src_line)
        pairs.append(ViewPair(ref, sources, scores, ref_line))
    if pos < len(lines):
        raise DataError(
            path,
            f"the header announces {count} views but the file has more entries",
            lines[pos][0],
        )
    return pairs


def read_pair(path: str | os.PathLike[str]) -> list[ViewPair]:
    """Reads and checks a ``pair.txt``.

    Raises:
        MissingFileError: the file does not exist.
        DataError: malformed or truncated file, a view listed twice or as its own source;
            the message names the file and line. (Whether every listed view exists is a
            property of the dataset: see :func:`mvskit.data.check_dataset`.)
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "pair file not found")
    return parse_pair(read_text_file(path, "pair"), path)


def format_pair(pairs: Iterable[ViewPair | Sequence[Any]]) -> str:
    """The text of a pair file. Each entry is a :class:`ViewPair`, ``(ref, sources)`` or
    ``(ref, sources, scores)``; missing scores are written as 0."""
    entries = []
    for entry in pairs:
        if isinstance(entry, ViewPair):
            ref, sources, scores = entry.ref, list(entry.sources), list(entry.scores)
        else:
            ref, sources, *rest = entry
            sources = list(sources)
            scores = list(rest[0]) if rest else []
        if not scores:
            scores = [0.0] * len(sources)
        if len(scores) != len(sources):
            raise ValueError(
                f"format_pair: view {ref} has {len(sources)} sources but {len(scores)} scores"
            )
        body = " ".join(f"{int(s)} {float(c):g}" for s, c in zip(sources, scores))
        entries.append(f"{int(ref)}\n{len(sources)}{' ' + body if body else ''}")
    return f"{len(entries)}\n" + "".join(e + "\n" for e in entries)


def write_pair(path: str | os.PathLike[str], pairs: Iterable[ViewPair | Sequence[Any]]) -> Path:
    """Writes a pair file atomically; see :func:`format_pair` for the accepted entries."""
    text = format_pair(pairs)
    path = Path(path)
    parse_pair(text, path)
    atomic_write_text(path, text)
    return path
