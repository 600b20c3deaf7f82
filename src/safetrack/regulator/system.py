"""The LTI system of eq. (1): x' = Ax + Bu, y = Cx."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from safetrack.errors import InvalidParameterError


def as_matrix(
    value: Any, field: str, shape: tuple[int | None, int | None] | None = None
) -> np.ndarray:
    """Return ``value`` as a finite 2-D float array, or raise naming ``field``."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(
            field, "must be a matrix of numbers", value, "give a list of equal-length rows"
        ) from exc
    if arr.ndim == 1 and shape is not None and shape[1] == 1:
        arr = arr.reshape(-1, 1)
    if arr.ndim != 2:
        raise InvalidParameterError(
            field, f"must be 2-D, has {arr.ndim} dimension(s)", value, "give a list of rows"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(
            field, "has NaN or infinite entries", value, "use finite numbers"
        )
    if shape is not None:
        for axis, want in enumerate(shape):
            if want is not None and arr.shape[axis] != want:
                raise InvalidParameterError(
                    field,
                    f"has shape {arr.shape}, expected {_shape_text(shape)}",
                    None,
                    "check the system dimensions",
                )
    arr.setflags(write=False)
    return arr


def _shape_text(shape: tuple[int | None, int | None]) -> str:
    return "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"


@dataclass(frozen=True, eq=False)
class LTISystem:
    """Linear time-invariant system (1) with n states, p inputs and m outputs.

    Matrices are validated (2-D, finite, consistent shapes) and stored read-only.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray

    def __post_init__(self) -> None:
        A = as_matrix(self.A, "A")
        n = A.shape[0]
        if A.shape != (n, n):
            raise InvalidParameterError("A", f"must be square, has shape {A.shape}", None, "")
        B = as_matrix(self.B, "B", (n, None))
        C = as_matrix(self.C, "C", (None, n))
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]

    @classmethod
    def from_statespace(cls, sys: Any) -> LTISystem:
        """Build from a continuous-time ``control.StateSpace`` (python-control); D must be zero."""
        dt = getattr(sys, "dt", 0)
        if dt not in (0, None):
            raise InvalidParameterError(
                "sys.dt", "must be a continuous-time system", dt, "use control.ss(..., dt=0)"
            )
        D = np.asarray(sys.D, dtype=float)
        if D.size and np.any(D != 0):
            raise InvalidParameterError(
                "sys.D", "must be zero: eq. (1) has no feedthrough", D.tolist(), "drop D"
            )
        return cls(np.asarray(sys.A), np.asarray(sys.B), np.asarray(sys.C))
