"""Error classes: every message says what is wrong and where (file, line, column or field)."""

from __future__ import annotations


class SamllmError(Exception):
    """Base class of every error samllm raises on purpose; the CLI prints it and exits non-zero."""


class SourceError(SamllmError):
    """A source file (highD CSV, ROS bag, converted recording) is missing, malformed or inconsistent.

    Args:
        message: what is wrong, in words a user can act on.
        path: the file, when known.
        line: 1-based line number in that file (the header is line 1 of a CSV), when known.
        column: column or field name, when known.
    """

    def __init__(self, message: str, path: object = None, line: int | None = None, column: str | None = None):
        self.path = None if path is None else str(path)
        self.line = line
        self.column = column
        where = []
        if self.path:
            where.append(self.path + (f":{line}" if line is not None else ""))
        elif line is not None:
            where.append(f"line {line}")
        if column:
            where.append(f"column {column!r}")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)
        self.reason = message


class SourceNotFound(SourceError, FileNotFoundError):
    """A source file or folder does not exist: a SourceError (the CLI's exit 2 message) that
    `except FileNotFoundError` / `except OSError` also catch, as for `open()`.

    Attributes:
        errno: errno.ENOENT; filename: the path; strerror: the message without the path.
    """

    def __init__(self, message: str, path: object = None, line: int | None = None, column: str | None = None):
        import errno

        super().__init__(message, path, line, column)
        self.errno = errno.ENOENT
        self.strerror = message
        self.filename = None if path is None else str(path)

    def __str__(self) -> str:
        # OSError's own str() would read "[Errno 2] ..."; keep SourceError's "PATH: message".
        return str(self.args[0]) if self.args else ""


class SchemaError(SamllmError):
    """A table does not conform to the unified schema (missing field, wrong type, bad value)."""
