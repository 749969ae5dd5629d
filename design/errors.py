"""Errors of the design package. Each inherits the matching builtin and carries structured fields."""

from __future__ import annotations


class DesignError(RuntimeError):
    """A design step could not be carried out (bad family, failed search, unusable plant).

    ``reason`` is a short machine-readable code; ``detail`` holds structured extras.
    """

    def __init__(self, message: str, *, reason: str = "error", **detail: object) -> None:
        super().__init__(message)
        self.reason = reason
        self.detail = detail


class SpecError(ValueError):
    """A spec or configuration field is unknown, missing or out of range.

    ``field`` names the offending field, ``value`` the value received and ``allowed`` what
    would have been accepted (a range, or the list of valid keys).
    """

    def __init__(self, field: str, value: object, allowed: str) -> None:
        super().__init__(f"{field} = {value!r} is not allowed: expected {allowed}")
        self.field = field
        self.value = value
        self.allowed = allowed


class DesignInfeasibleError(DesignError, ValueError):
    """No loop can meet a bound: names the spec and the frequency (rad/s) where it fails."""

    def __init__(self, message: str, *, spec: str, omega_rad_s: float, **detail: object) -> None:
        super().__init__(f"{spec} at {omega_rad_s:g} rad/s: {message}", reason="infeasible",
                         **detail)
        self.spec = spec
        self.omega_rad_s = float(omega_rad_s)
