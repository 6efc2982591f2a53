"""Errors raised by the toolkit.

Every error a user can cause names the offending value and what is allowed, in one
line, so that the CLI can print it without a traceback.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A hyperparameter, option or file that is out of range or malformed."""


class DivergenceError(RuntimeError):
    """A simulation whose plant or reservoir state left the finite range.

    Parameters
    ----------
    message : str
        What diverged.
    time : float
        Simulated time at which it happened.
    """

    def __init__(self, message: str, time: float):
        super().__init__(f"{message} at t = {time:.6g}")
        self.time = float(time)


class ExplorationDivergedError(ConfigError):
    """A training run whose exploration drove the plant out of its bounds.

    A :class:`ConfigError` (the CLI prints it in one line and exits 2): the remedy is a
    smaller exploration amplitude ``p``. Callers that retry gentler (the cross-system
    benchmark's auto designs) catch this type.

    Parameters
    ----------
    message : str
        What diverged and what to change.
    time : float
        Simulated time at which the exploration left the bounds.
    """

    def __init__(self, message: str, time: float):
        super().__init__(message)
        self.time = float(time)


def check(condition: object, message: str) -> None:
    """Raise :class:`ConfigError` with ``message`` unless ``condition`` holds."""
    if not condition:
        raise ConfigError(message)
