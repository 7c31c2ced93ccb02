"""Secondary objectives for the redundancy: a joint velocity qdot_0 the solver projects into the
null space of the outputs, so that they change no output (:class:`Objective`).

Each objective reads the kinematics the chain already computed this cycle (Pinocchio data after
:meth:`FeatureChain.update`) and returns qdot_0 over the controlled joints.
"""

from mobitasc.task.objectives.joint_value import PreferredJointValue
from mobitasc.task.objectives.manipulability import Manipulability
from mobitasc.task.objectives.objective import Objective
from mobitasc.task.objectives.plane_clearance import PlaneClearance
from mobitasc.task.objectives.posture import PreferredPosture

__all__ = ["Manipulability", "Objective", "PlaneClearance", "PreferredJointValue", "PreferredPosture"]
