"""The output regulator of Theorem 1: k(x, g) = Kx + (U - KX)g, eq. (5)."""

from __future__ import annotations

import numpy as np

from safetrack.design import RegulatorDesign


def output_regulator_input(x: np.ndarray, g: np.ndarray, design: RegulatorDesign) -> np.ndarray:
    """u = Kx + (U - KX)g, eq. (5); drives y = Cx to a constant g exponentially (eq. 6)."""
    return design.K @ x + design.feedforward @ g
