"""Baseline safety layers that plug into the same simulator as the PBF governor (Fig. 1's
"governor" block replaced): unguarded carrot tracking, a CBF-QP safety filter, and NMPC
(:mod:`safetrack.baselines.nmpc`, needs the optional extra ``mpc``)."""

from safetrack.baselines.base import Method, MethodCommand, MethodRun, carrot_point
from safetrack.baselines.carrot import UnguardedTracking
from safetrack.baselines.cbf_qp import CbfQpFilter

__all__ = [
    "CbfQpFilter",
    "Method",
    "MethodCommand",
    "MethodRun",
    "UnguardedTracking",
    "carrot_point",
]
