"""The exceptions of the datasets layer."""

from __future__ import annotations

from cimloc.errors import InputError


class DatasetError(InputError):
    """A dataset file or folder that does not hold what is expected.

    Raised with ``path=``, ``line=`` and ``field=`` so the message names the file, the line
    or field, what was found and what was expected.
    """


class SceneFrameError(DatasetError):
    """A cloud or trajectory from which no frame can be estimated, or a bad gravity vector."""
