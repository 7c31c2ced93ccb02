"""The exceptions of mobitasc: one root, one subclass per package.

Catch :class:`MobitascError` for anything the library raises on purpose. Each error's message
names the field, key, file or line at fault and what is allowed. The subclasses keep the builtin
base they had (``ValueError`` for bad input, ``ConnectionError`` for a lost link), so code that
caught those still does.
"""

from __future__ import annotations


class MobitascError(Exception):
    """Root of every error mobitasc raises on purpose."""


class RobotModelError(MobitascError, ValueError):
    """A robot description (URDF, arrangement, frame or joint name) that cannot be used."""


class TaskSpecError(MobitascError, ValueError):
    """A task specification, constraint, objective or limit that cannot work; or bad cycle input."""


class SolverError(MobitascError, ValueError):
    """A solver's settings or inputs that cannot work."""


class EstimatorError(MobitascError, ValueError):
    """An estimator configuration or measurement that cannot be used."""


class SimConfigError(MobitascError, ValueError):
    """A simulator setting that does not exist or is out of range."""


class ScenarioError(MobitascError, ValueError):
    """A scenario setting that does not exist or is out of range; the message names the key."""


class SkillError(MobitascError, ValueError):
    """A skill file or specification that cannot run; the message names the file, line and field."""


class LogFormatError(MobitascError, ValueError):
    """A log or bag that cannot be read; the message names the file and line."""


class LinkError(MobitascError, ConnectionError):
    """The link to the robot failed or was lost."""


class RenderError(SimConfigError):
    """The simulator's offscreen renderer cannot start here (no OpenGL backend) or cannot write its video."""
