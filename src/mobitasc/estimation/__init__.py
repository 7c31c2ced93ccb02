"""Base-pose estimation (paper Sec. III-D): the 11-state EKF with out-of-sequence camera frames.

    from mobitasc.estimation import BaseEstimator, EstimatorConfig, OOSM_METHODS
    est = BaseEstimator(EstimatorConfig(), method="replay", initial_pose=(x, y, psi), initial_time=0.0)
    est.push(measurement)        # -> bool; rejections counted in est.stats
    state = est.estimate(t)      # BaseState at time t, predicted ahead if asked

``estimate_log`` runs a recorded log; ``mobitasc estimate`` is its command line.
"""

from mobitasc.estimation.config import ConfigError, EstimatorConfig
from mobitasc.estimation.filter import BaseEstimator, BaseState
from mobitasc.estimation.offline import EST_COLUMNS, estimate_log
from mobitasc.estimation.oosm import OOSM_METHODS
from mobitasc.estimation.readings import REJECTION_REASONS, EstimatorStats

__all__ = [
    "EST_COLUMNS",
    "OOSM_METHODS",
    "REJECTION_REASONS",
    "BaseEstimator",
    "BaseState",
    "ConfigError",
    "EstimatorConfig",
    "EstimatorStats",
    "estimate_log",
]
