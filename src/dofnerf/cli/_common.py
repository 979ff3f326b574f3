"""Shared CLI plumbing: plugin search path, one-line user errors, exit codes."""

from __future__ import annotations

import functools
import sys
from typing import Callable, TypeVar

import dofnerf.config  # noqa: F401 - registers the run-folder resolver before Hydra composes (also in launcher workers)
from dofnerf.errors import USER_ERROR_EXIT_CODE, DofnerfError
from dofnerf.plugins import register_search_path_plugin

F = TypeVar("F", bound=Callable)


def user_errors_exit(func: F) -> F:
    """Run ``func``; a DofnerfError becomes one ``error: ...`` line on stderr and exit status 2."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except DofnerfError as exc:
            print(f"error: {exc}", file=sys.stderr)
            sys.exit(USER_ERROR_EXIT_CODE)
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            sys.exit(130)

    return wrapper  # type: ignore[return-value]


def prepare_hydra() -> None:
    """Register the plugin search path before Hydra composes anything."""
    register_search_path_plugin()
