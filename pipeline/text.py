"""Text from the air (SSIDs, device names) made safe to show in a terminal and to store.

An SSID is up to 32 arbitrary bytes chosen by whoever runs the access point: escape sequences
(`\\x1b[2J` clears the screen, OSC sequences set the title or the clipboard), other control
characters, right-to-left overrides that visually reorder what follows, zero-width characters,
invalid UTF-8. Two functions, one per destination:

* `sanitize_for_terminal(text)` — for every widget/line that shows such text: control,
  format (bidi, zero-width) and unpaired-surrogate characters become visible `\\xNN` / `\\uNNNN`
  escapes, so what is shown is unambiguous and inert. (Rich/Textual markup is a separate
  matter: pass the result as a `rich.text.Text`, never as a markup string.)
* `surrogates_to_escapes(text)` — for text decoded with `surrogateescape` (command output):
  the undecodable bytes become `\\xNN`, so the string can be encoded as UTF-8 (ROS messages,
  CSV files) and nothing is lost.
* `escape_ssid(text)` / `unescape_ssid(text)` — for files people open in a spreadsheet
  (aps.csv): iw's `\\xNN` form, reversible (docs/pipeline.md, "SSIDs in aps.csv").
"""

from __future__ import annotations

import re
import unicodedata

# Categories shown as escapes: Cc control (C0, DEL, C1), Cf format (bidi embeddings/overrides/
# isolates, LRM/RLM, zero-width space/joiners, BOM, soft hyphen), Cs surrogates, Zl/Zp separators.
_UNSAFE_CATEGORIES = frozenset({"Cc", "Cf", "Cs", "Zl", "Zp"})


def _escape(ch: str) -> str:
    code = ord(ch)
    if 0xDC80 <= code <= 0xDCFF:  # a byte that was not UTF-8 (surrogateescape)
        return f"\\x{code - 0xDC00:02x}"
    if code <= 0xFF:
        return f"\\x{code:02x}"
    return f"\\u{code:04x}"


def sanitize_for_terminal(text: str, max_len: int | None = None) -> str:
    """`text` with every character that could act on a terminal shown as an inert escape.

    Printable characters (any script, emoji, spaces) are kept; tabs and newlines are escaped
    too (one table cell, one log line). Backslashes are kept as they are.

    Args:
        text: untrusted text (an SSID, a device name).
        max_len: cut the result to this many characters (an escape is never cut in half).

    Returns:
        A string safe to write to a terminal.
    """
    out: list[str] = []
    length = 0
    for ch in str(text):
        piece = _escape(ch) if unicodedata.category(ch) in _UNSAFE_CATEGORIES else ch
        if max_len is not None and length + len(piece) > max_len:
            break
        out.append(piece)
        length += len(piece)
    return "".join(out)


def surrogates_to_escapes(text: str) -> str:
    """Undecodable bytes of a `surrogateescape`-decoded string as `\\xNN` (valid UTF-8 after)."""
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


# Spreadsheet formula triggers (OWASP "CSV Injection"): a cell starting with one of these is
# evaluated by Excel/LibreOffice/Sheets (=HYPERLINK(…), +cmd|…, @SUM(…)). Tab and CR, also on
# OWASP's list, are control characters and escaped anyway.
FORMULA_TRIGGERS = frozenset("=+-@")


def _byte_escapes(ch: str) -> str:
    code = ord(ch)
    if 0xDC80 <= code <= 0xDCFF:  # an undecodable byte (surrogateescape): the byte itself
        return f"\\x{code - 0xDC00:02x}"
    return "".join(f"\\x{b:02x}" for b in ch.encode("utf-8"))


def escape_ssid(text: str) -> str:
    """An SSID as iw prints it (iw `util.c` print_ssid_escaped), for a file a spreadsheet may open.

    `\\xNN` for: every byte of a control, format (bidi, zero-width) or separator character; a
    backslash (so every backslash in the result starts an escape); a space at either end; and a
    leading `= + - @` (a spreadsheet would run the cell as a formula: the cell now starts with a
    backslash, which no spreadsheet evaluates). Printable characters of any script are kept
    (iw, working on bytes in the C locale, escapes every non-ASCII byte too; aps.csv is UTF-8).
    `unescape_ssid` gives the original back, exactly.
    """
    out = []
    last = len(text) - 1
    for i, ch in enumerate(text):
        if (ch == "\\" or unicodedata.category(ch) in _UNSAFE_CATEGORIES or (ch == " " and i in (0, last))
                or (i == 0 and ch in FORMULA_TRIGGERS)):
            out.append(_byte_escapes(ch))
        else:
            out.append(ch)
    return "".join(out)


_BYTE_ESCAPE = re.compile(rb"\\x([0-9a-fA-F]{2})")


def unescape_ssid(text: str) -> str:
    """The SSID `escape_ssid` escaped: `\\xNN` → that byte, then UTF-8 (bytes that are not
    UTF-8 come back as `surrogateescape` characters, as they were)."""
    raw = _BYTE_ESCAPE.sub(lambda m: bytes((int(m.group(1), 16),)), text.encode("utf-8", "surrogateescape"))
    return raw.decode("utf-8", "surrogateescape")
