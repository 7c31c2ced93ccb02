"""Velocity-level solvers for A qdot = b: weighted pseudoinverse (damped) and a QP within velocity bounds."""

from mobitasc.solver.protocol import Solver
from mobitasc.solver.qp import JointLimitQP
from mobitasc.solver.wpinv import Damping, WeightedPseudoInverse

__all__ = ["Damping", "JointLimitQP", "Solver", "WeightedPseudoInverse"]
