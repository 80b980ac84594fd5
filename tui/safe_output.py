"""stdout of the non-interactive verbs, with every control character escaped on the way out.

Paths, SSIDs, topic names and library messages reach the CLI's reports in many places; escaping
each at its `print` is easy to forget once. The verbs' stdout is plain text and ASCII JSON (no
colours, no cursor movement: progress goes to stderr), so escaping every control character but
the newline there is lossless for what we mean to print and makes what data smuggles in inert.
`drive` (the Textual app) keeps the real stdout.
"""

from __future__ import annotations

import io
from typing import TextIO

from pipeline.text import sanitize_for_terminal


class EscapingStream(io.TextIOBase):
    """A text stream that writes `sanitize_for_terminal` of each line (newlines kept) to `raw`."""

    def __init__(self, raw: TextIO) -> None:
        super().__init__()
        self.raw = raw

    def write(self, text: str) -> int:
        self.raw.write("\n".join(sanitize_for_terminal(part) for part in text.split("\n")))
        return len(text)

    def flush(self) -> None:
        self.raw.flush()

    def isatty(self) -> bool:
        return self.raw.isatty()

    def fileno(self) -> int:
        return self.raw.fileno()

    @property
    def encoding(self) -> str:  # type: ignore[override]
        return self.raw.encoding
