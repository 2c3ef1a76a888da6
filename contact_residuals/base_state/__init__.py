"""Base orientation, velocity and position from the IMU, the encoders and the loaded feet."""

from .estimator import BaseStateEstimator, BaseStateNoise, BaseStateOutput, estimate_base_state
from .stance import StanceThresholds, detect_stance

__all__ = [
    "BaseStateEstimator",
    "BaseStateNoise",
    "BaseStateOutput",
    "StanceThresholds",
    "detect_stance",
    "estimate_base_state",
]
