"""Base orientation, velocity and position from the IMU, the encoders and the loaded feet."""

from contact_residuals.base_state.estimator import (
    BaseStateEstimator,
    BaseStateNoise,
    BaseStateOutput,
    estimate_base_state,
)
from contact_residuals.base_state.stance import StanceThresholds, detect_stance

__all__ = [
    "BaseStateEstimator",
    "BaseStateNoise",
    "BaseStateOutput",
    "StanceThresholds",
    "detect_stance",
    "estimate_base_state",
]
