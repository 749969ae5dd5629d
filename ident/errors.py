"""Errors of the identification library.

Both inherit the matching builtin so that callers who do not know the workbench can still catch
them, and both carry structured fields for the CLI (one line on stderr) and for tests.
"""

from __future__ import annotations


class IdentDataError(ValueError):
    """The data cannot be identified from: too short, no excitation, NaN/inf, bad time base.

    ``reason`` is a short machine-readable code (``too_short``, ``constant_input``,
    ``non_finite``, ``non_uniform_time``, ``shape``, ``bad_argument``), ``index`` the first bad
    sample when there is one, ``field`` the argument concerned.
    """

    def __init__(self, message: str, *, reason: str, field: str = "", index: int | None = None) -> None:
        super().__init__(message)
        self.reason = reason
        self.field = field
        self.index = index


class IdentificationError(RuntimeError):
    """A fit did not produce a model that can be trusted (did not converge, unstable, singular).

    ``reason`` is a short code (``not_converged``, ``non_finite``, ``optimizer_failed``),
    ``structure`` the model structure, ``detail`` the optimiser's own message.
    """

    def __init__(self, message: str, *, reason: str, structure: str = "", detail: str = "") -> None:
        super().__init__(message)
        self.reason = reason
        self.structure = structure
        self.detail = detail
