"""Reading uploaded text files one line (or CSV row) at a time, without a copy of the text."""

from __future__ import annotations

import csv
from collections.abc import Iterator

from covpath.errors import InvalidInput
from covpath.loaders._common import _short


def lines(text: str) -> Iterator[str]:
    """The lines of ``text`` with their ``\\n`` (as ``io.StringIO`` gives them, which copies the text)."""
    start, n = 0, len(text)
    while start < n:
        end = text.find("\n", start)
        end = n if end < 0 else end + 1
        yield text[start:end]
        start = end


def csv_rows(text: str, field: str) -> Iterator[tuple[int, list[str]]]:
    """The non-blank rows of a CSV with their line numbers (1-based), one at a time; malformed CSV is an
    :class:`~covpath.errors.InvalidInput` naming ``field``."""
    reader = csv.reader(lines(text))
    try:
        for row in reader:
            if any(map(str.strip, row)):
                yield reader.line_num, row
    except csv.Error as exc:
        raise InvalidInput(f"is not valid CSV: {_short(exc)}", field) from exc
