"""Skills as data: states, constraints and monitors in a file, run by the one control loop.

A skill (:class:`SkillSpec`) is read from YAML (:func:`load_skill`; a shipped one by its name) or
built from Python data with the same names (:func:`build_skill`), checked on reading, bound to a
robot and run as the loop's strategy (:class:`Skill`). docs/skills.md is the reference.
"""

from mobitasc.errors import SkillError
from mobitasc.skill.reader import build_skill, load_skill, shipped_skills, skill_path
from mobitasc.skill.runtime import Skill
from mobitasc.skill.spec import SkillSpec

__all__ = ["Skill", "SkillError", "SkillSpec", "build_skill", "load_skill", "shipped_skills", "skill_path"]
