"""Exceptions raised by carfollow.

Every error the package raises on bad input derives from :class:`CarfollowError` and from the
builtin that fits (``ValueError`` for bad values, ``RuntimeError`` for misuse), so both
``except carfollow.CarfollowError`` and ``except ValueError`` work.
"""

from __future__ import annotations

__all__ = ["ActionError", "CarfollowError", "ConfigError", "ShapeError", "StateError"]


class CarfollowError(Exception):
    """Base class of every carfollow error."""


class ConfigError(CarfollowError, ValueError):
    """A configuration value is unknown, of the wrong type or out of its allowed range."""


class ActionError(CarfollowError, ValueError):
    """An action (or observation given to a policy) is not finite."""


class ShapeError(CarfollowError, ValueError):
    """An array has the wrong shape."""


class StateError(CarfollowError, RuntimeError):
    """An operation is not valid in the object's current state (e.g. ``step`` after the end)."""
