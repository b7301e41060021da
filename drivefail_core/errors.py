"""Errors a user can cause (bad files, bad arguments), by kind, so callers branch on the type.

Every one is a :class:`DrivefailError`: the CLI prints it as one line and exits 1; the app shows
it with ``st.error``. The message names the file, the column or row, and what was expected.
"""
from __future__ import annotations


class DrivefailError(Exception):
    """A user-caused error. The message names the file, the column or row, and what was expected."""


class NotFoundError(DrivefailError):
    """A file, run, drive, checkpoint or video that does not exist."""


class IncompleteError(DrivefailError):
    """Something that exists but is not whole: a run missing a file, a truncated checkpoint."""


class BadDataError(DrivefailError):
    """Data that exists but is wrong: an unreadable file, a bad column or row, a damaged video.

    ``path``, ``column`` and ``row`` say where, when known (the message says it too).
    """

    def __init__(self, message: str, *, path=None, column: str | None = None, row=None):
        super().__init__(message)
        self.path = None if path is None else str(path)
        self.column = column
        self.row = row


class DisjointRunsError(DrivefailError):
    """Two runs that cannot be compared: they evaluated no (drive, frame) in common."""
