"""Shared CLI plumbing: plugin search path, one-line user errors, exit codes."""

from __future__ import annotations

import functools
import os
import sys
from typing import Callable, TypeVar

from hydra.errors import CompactHydraException

import dofnerf.config  # noqa: F401 - registers the schemas and resolvers before Hydra composes (also in launcher workers)
from dofnerf.config import composition_error_message
from dofnerf.errors import USER_ERROR_EXIT_CODE, DofnerfError
from dofnerf.plugins import register_search_path_plugin

F = TypeVar("F", bound=Callable)

#: Hydra re-raises errors instead of printing them when this environment variable is set.
HYDRA_FULL_ERROR = "HYDRA_FULL_ERROR"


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


def run_hydra_app(app: Callable[[], None]) -> None:
    """Run a ``@hydra.main`` app; a value of the wrong type met while composing (``train.lr=abc``)
    becomes one ``error: <key>: ...`` line and exit status 2, like every other user error.

    Hydra prints composition errors itself (several lines, exit 1) unless HYDRA_FULL_ERROR is set, in
    which case it re-raises them: the variable is set for the call, and every error other than a wrong
    type is printed as Hydra would (its message, exit 1) or, for a programming error, re-raised.
    """
    previous = os.environ.get(HYDRA_FULL_ERROR)
    os.environ[HYDRA_FULL_ERROR] = "1"
    try:
        app()
    except Exception as exc:  # noqa: BLE001 - sorted below: user errors get one line, the rest as Hydra does
        if previous == "1":
            raise
        message = composition_error_message(exc)
        if message is not None:
            print(f"error: {message}", file=sys.stderr)
            sys.exit(USER_ERROR_EXIT_CODE)
        if _is_hydra_user_error(exc):
            print(str(exc), file=sys.stderr)
            if exc.__cause__ is not None and type(exc.__cause__).__module__.startswith("omegaconf"):
                print(str(exc.__cause__), file=sys.stderr)
            sys.exit(1)
        raise
    finally:
        if previous is None:
            os.environ.pop(HYDRA_FULL_ERROR, None)
        else:
            os.environ[HYDRA_FULL_ERROR] = previous


def _is_hydra_user_error(exc: BaseException) -> bool:
    """Whether Hydra would print ``exc`` as a message without a traceback (a CompactHydraException:
    an unknown option, an override that does not parse, a missing config)."""
    return isinstance(exc, CompactHydraException)
