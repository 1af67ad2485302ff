"""Exceptions raised by the numerical core.

Every error the core raises on purpose is an :class:`RgpcError`; a bad value or a design that
cannot be made (:class:`ConfigError`, :class:`DesignError` and its subclasses) is also a
``ValueError``, and :class:`SolverTimeoutError` also a ``TimeoutError``, so callers may catch
the specific class or the built-in one.  Messages are written for a user: they
name the field or assumption at fault, the offending value and what to change.
"""

__all__ = ['RgpcError', 'ConfigError', 'DesignError', 'SingularProblemError',
           'InfeasibleProblemError', 'SolverTimeoutError']


class RgpcError(Exception):
    """Base class of every error the core raises on purpose."""


class ConfigError(RgpcError, ValueError):
    """A configuration value is missing, of the wrong type or outside its allowed range."""


class DesignError(RgpcError, ValueError):
    """A design step failed or produced a law that must not be served."""


class SingularProblemError(DesignError):
    """An H-infinity problem violates a standing assumption of the Riccati solution."""


class InfeasibleProblemError(DesignError):
    """No stabilizing controller reaches the required performance level."""


class SolverTimeoutError(DesignError, TimeoutError):
    """A solver did not finish within its time budget."""
