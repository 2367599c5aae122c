"""The studies layer's exceptions: bad sweep specifications, mismatched result folders, failed cells."""

from __future__ import annotations

from cimloc.errors import InputError


class StudyError(InputError):
    """Bad input to a sweep or a report: an unknown kind, a bad grid value, a foreign results folder."""


class SweepIncomplete(StudyError):
    """Some cells of a sweep failed; the finished ones are on disk and a re-run retries the rest."""

    exit_code = 3


class NoWorkers(StudyError):
    """The sweep's cluster had no workers for longer than allowed; the finished cells are on disk."""

    exit_code = 4
