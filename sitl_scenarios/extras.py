"""Optional dependencies: a clear error naming the extra to install, before any work is done."""

from __future__ import annotations

import importlib.util

from onboard.errors import UavfError

__all__ = ["require", "available", "MissingExtraError"]


class MissingExtraError(UavfError):
    """An optional dependency is not installed (exit status 2, like any bad input)."""

    exit_status = 2


def available(module: str) -> bool:
    """Whether ``module`` can be imported."""
    return importlib.util.find_spec(module) is not None


def require(module: str, extra: str, purpose: str, option: str = "") -> None:
    """Raise a one-line :class:`MissingExtraError` (exit 2) unless ``module`` is installed.

    ``purpose`` says what needs it; ``option`` names the switch that does without it, if any.
    """
    if not available(module):
        alt = f" (or run with {option})" if option else ""
        raise MissingExtraError(f"{purpose} need {module}: pip install 'uav-formation[{extra}]'{alt}")
