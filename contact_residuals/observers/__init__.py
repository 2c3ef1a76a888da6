"""Residual observers: classical (eq. 7-8), internal (eq. 10-12) and external (eq. 16-17)
residuals, joint friction, F/T sensors, batch runs over arrays, and the reference filter
that filters the truth like a residual.

Uses :mod:`contact_residuals.dynamics` only.
"""

from contact_residuals.observers.batch import run_observers
from contact_residuals.observers.classical import ClassicalResidualObserver
from contact_residuals.observers.friction import JointFriction
from contact_residuals.observers.ft_sensors import FTSensors
from contact_residuals.observers.reference_filter import first_order_filter
from contact_residuals.observers.residual import ResidualObserver, ResidualOutput

__all__ = [
    "ClassicalResidualObserver",
    "FTSensors",
    "JointFriction",
    "ResidualObserver",
    "ResidualOutput",
    "first_order_filter",
    "run_observers",
]
