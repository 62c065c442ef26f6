"""Reading a user's text file (YAML config, scenario, map, order) so every failure is one line.

A binary file handed to ``--map``, ``--scenario`` or ``--config`` (a PGM instead of its YAML)
must not end in a ``UnicodeDecodeError`` traceback; the callers turn :class:`TextFileError`
into their own error type, which names the file (and exits 2 on the command line).
"""

from __future__ import annotations

from pathlib import Path


class TextFileError(ValueError):
    """The file cannot be read as UTF-8 text; ``str()`` is one line without the path."""


def read_text(path: str | Path, what: str = "file") -> str:
    """The UTF-8 text of ``path``; :class:`TextFileError` when unreadable or not text, its
    message naming the file as ``what`` ("cannot read map file: ...")."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise TextFileError(f"cannot read {what}: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise TextFileError(f"{what} is not a text file (byte offset {exc.start} is not UTF-8: "
                            f"0x{data[exc.start]:02x})") from None


def yaml_error_line(exc: BaseException) -> str:
    """One line for a PyYAML error: what went wrong and where (line, column are 1-based)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None)
    if problem is None and hasattr(exc, "reason"):  # yaml.reader.ReaderError: a control character
        char = getattr(exc, "character", None)
        problem = f"{exc.reason} (#x{char:04x})" if isinstance(char, int) else str(exc.reason)
        position = getattr(exc, "position", None)
        return f"invalid YAML at character offset {position}: {problem}" if position is not None else f"invalid YAML: {problem}"
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    text = problem if problem is not None else str(exc)
    return f"invalid YAML{where}: {' '.join(str(text).split())}"
