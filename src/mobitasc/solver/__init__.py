"""Velocity-level solvers for A qdot = b: weighted pseudoinverse (damped) and a QP with joint limits."""

from mobitasc.solver.qp import JointLimitQP
from mobitasc.solver.wpinv import Damping, WeightedPseudoInverse

__all__ = ["Damping", "JointLimitQP", "WeightedPseudoInverse"]
