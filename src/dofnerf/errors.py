"""User-facing errors.

Anything the user can fix (a bad path, a bad config value, corrupt data) raises :class:`DofnerfError`
(or a subclass) with one message that names the file, key or value and says what was expected.
The CLIs catch it, print the message on one line to stderr and exit with status 2: never a traceback
for a user error. Programming errors stay ordinary exceptions.
"""

from __future__ import annotations


class DofnerfError(Exception):
    """A user error with a clear, one-line message."""


class DataError(DofnerfError):
    """Bad or missing data on disk (scene folders, poses, images)."""


class ConfigError(DofnerfError):
    """A config value that cannot work (names the key and the value)."""


USER_ERROR_EXIT_CODE = 2
