"""The library's error types: every user mistake surfaces as one of these."""

from __future__ import annotations

import difflib
import os


class OslecsError(Exception):
    """Base class of every error oslecs raises on purpose."""


class FormatError(OslecsError, ValueError):
    """A file could not be read: it names the file, where in it, and what was wrong.

    Parameters
    ----------
    path : str or os.PathLike
        The file that was being read.
    message : str
        What was found and what was expected.
    line : int, optional
        1-based line number (text formats).
    where : str, optional
        A JSON path or accessor description (glTF), a block name, ...
    """

    def __init__(self, path, message: str, *, line: int | None = None, where: str | None = None):
        self.path = os.fspath(path) if path is not None else None
        self.line = line
        self.where = where
        self.detail = message
        location = self.path or "<input>"
        if line is not None:
            location += f", line {line}"
        if where:
            location += f", {where}"
        super().__init__(f"{location}: {message}")


class ApiError(OslecsError, ValueError):
    """An argument given to a public function was invalid (wrong shape, unknown name, ...)."""


def did_you_mean(word, options, cutoff: float = 0.6) -> str:
    """``'; did you mean "x"?'`` for the closest of ``options`` to ``word``, or ``""``: the one
    suggestion every error message of oslecs makes."""
    close = difflib.get_close_matches(str(word), list(options), n=1, cutoff=cutoff)
    return f'; did you mean "{close[0]}"?' if close else ""


class ResourceError(OslecsError, MemoryError):
    """A request would need more memory (or disk, or frames) than its limit allows; nothing was
    allocated or written."""


class FormatWarning(UserWarning):
    """A file was readable but not quite as its format says (e.g. more frames than declared)."""
