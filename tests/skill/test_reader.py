"""Each kind of mistake in a skill file: one error naming the file, the line and the field, and what is
allowed; found when the file is read, or when it is bound to the robot, before anything moves."""

import pytest

from mobitasc.experiments.episode import knowledge_of
from mobitasc.experiments.scenario import load_scenario
from mobitasc.robots import load_arrangement
from mobitasc.skill import Skill, SkillError, build_skill, load_skill
from mobitasc.skill.reader import SHIPPED

TEXT = (SHIPPED / "pick_and_place.yaml").read_text()


def line_of(text: str, fragment: str) -> int:
    return text[: text.index(fragment)].count("\n") + 1


def mistake(tmp_path, old: str, new: str, at: str | None = None):
    """The shipped skill with ``old`` replaced by ``new``; the error it gives and the line of ``at`` (default ``new``)."""
    assert old in TEXT
    text = TEXT.replace(old, new, 1)
    path = tmp_path / "skill.yaml"
    path.write_text(text)
    with pytest.raises(SkillError) as raised:
        load_skill(path)
    message = str(raised.value)
    assert "\n" not in message
    return message, f"{path}:{line_of(text, at or new)}:"


def bound(tmp_path, old: str, new: str):
    path = tmp_path / "skill.yaml"
    path.write_text(TEXT.replace(old, new, 1))
    spec = load_skill(path)  # the file itself reads
    scenario = load_scenario()
    with pytest.raises(SkillError) as raised:
        Skill(spec, load_arrangement("arm_fixed"), scenario.strategy, knowledge_of(scenario.sim.scene), 0.004)
    return str(raised.value), path


def test_the_shipped_skills_read_and_bind():
    scenario = load_scenario()
    for name in ("pick_and_place", "slide_along_wall"):
        spec = load_skill(name)
        skill = Skill(spec, load_arrangement("arm_fixed"), scenario.strategy, knowledge_of(scenario.sim.scene), 0.004)
        assert skill.state_names[-1] == "safe_hold" and spec.initial in spec.states


def test_an_unknown_key(tmp_path):
    message, where = mistake(
        tmp_path,
        "    holding: true\n    needs_base: true\n    constraints: {all: hold}\n    move:\n      - ",
        "    holding: true\n    needs_bas: true\n    constraints: {all: hold}\n    move:\n      - ",
        "needs_bas",
    )
    assert message.startswith(f"{where} approach.needs_bas: unknown key; allowed: number, task")


def test_an_unknown_output(tmp_path):
    message, where = mistake(
        tmp_path, 'z: {velocity: "${-strategy.pick_speed}"}', 'w: {velocity: "${-strategy.pick_speed}"}'
    )
    assert message.startswith(
        f"{where} pick_descend.constraints.w: not an output of the task; outputs: all, x, y, z, phi"
    )


def test_an_unknown_monitor_kind(tmp_path):
    message, where = mistake(tmp_path, "- {when: reached, to: approach}", "- {when: arrived, to: approach}")
    assert message.startswith(f"{where} transport.transitions.when: unknown monitor 'arrived'; allowed: force, moved")


def test_an_unknown_action(tmp_path):
    message, where = mistake(tmp_path, "on_entry: [tare]", "on_entry: [zero_ft]")
    assert message.startswith(f"{where} contact_z.on_entry[0]: 'zero_ft'; allowed actions: vacuum, tare, record")


def test_a_transition_to_a_missing_state(tmp_path):
    message, where = mistake(tmp_path, "- {when: reached, to: contact_z}", "- {when: reached, to: contact_w}")
    assert message.startswith(
        f"{where} approach.transitions.to: 'contact_w' is not a state; states: return, pick_approach"
    )


def test_a_state_no_transition_reaches(tmp_path):
    message, where = mistake(
        tmp_path, "  done:\n", "  lost:\n    number: 6\n    task: place\n    final: true\n  done:\n", "  lost:"
    )
    assert message == f"{where} lost: no transition reaches this state from 'pick_approach'"


def test_a_state_without_a_way_out(tmp_path):
    message, where = mistake(tmp_path, "      - {when: reached, to: approach}\n", "", "  transport:")
    assert message == f"{where} transport: has no transition out and is not final: the skill would stop there"


def test_no_final_state(tmp_path):
    message, _ = mistake(tmp_path, "    final: true\n", "    transitions: [{when: move_done, to: return}]\n")
    assert "states: no state is final: mark where the skill ends with final: true" in message


def test_a_transition_with_no_target_or_both(tmp_path):
    message, where = mistake(tmp_path, "- {when: reached, to: approach}", "- {when: reached}")
    assert (
        message
        == f"{where} transport.transitions: each transition names its next state under to:, or fail: with a reason"
    )


def test_an_expression_reading_an_unknown_name(tmp_path):
    message, where = mistake(tmp_path, "time: ${strategy.lift_time}", "time: ${stratgy.lift_time}")  # pick_lift's
    assert message.startswith(f"{where} pick_lift.move.time: ${{stratgy.lift_time}}: unknown name 'stratgy'; allowed:")


def test_an_expression_that_is_not_allowed(tmp_path):
    message, where = mistake(tmp_path, "time: ${strategy.lift_time}", "time: ${strategy.__class__}")
    assert message == f"{where} pick_lift.move.time: ${{strategy.__class__}}: '__class__' is not a setting"
    message, where = mistake(tmp_path, "time: ${strategy.lift_time}", "time: ${[t for t in items]}")
    assert "ListComp is not allowed in an expression" in message and message.startswith(where)


def test_a_reference_of_the_wrong_unit(tmp_path):
    message, where = mistake(tmp_path, 'z: {velocity: "${-strategy.search_speed_z}"}', "z: {velocity: -10.0}")
    assert message == f"{where} contact_z.constraints.z.velocity: -10.0 m/s is beyond +-2 m/s; is it in the wrong unit?"
    message, where = mistake(
        tmp_path,
        '"${above_stand}", "${entry.phi}", 0.0, "${pi}"]\n      time',
        '"${above_stand}", "${entry.phi}", 0.0, 180.0]\n      time',
        "180.0",
    )
    assert message == f"{where} pick_approach.move.to[5]: 180.0 rad is beyond +-6.28319 rad; is it in the wrong unit?"


def test_a_force_constraint_outside_contact(tmp_path):
    message, where = mistake(
        tmp_path,
        "    contact: true\n    constraints:\n      z: {force",
        "    constraints:\n      z: {force",
        "z: {force",
    )
    assert message.startswith(f"{where} contact_y.constraints.z: a force constraint needs contact: true in its state")


def test_a_key_written_twice_and_broken_yaml(tmp_path):
    message, _ = mistake(tmp_path, "    number: 3\n", "    number: 3\n    number: 4\n")
    assert "duplicate key 'number' (first at line" in message
    path = tmp_path / "broken.yaml"
    path.write_text("skill: x\nstates: [a\n")
    with pytest.raises(SkillError, match=r"broken.yaml'?: not valid YAML: line \d+, column \d+"):
        load_skill(path)


def test_a_frame_the_robot_lacks(tmp_path):
    message, path = bound(tmp_path, "f1: plate_corner", "f1: plate_centre")
    assert message.startswith(f"{path}:{line_of(TEXT, 'place:  #')}: tasks.place:") and "plate_centre" in message


def test_a_joint_group_the_robot_lacks(tmp_path):
    message, path = bound(tmp_path, "uncertain: base", "uncertain: wheels")
    assert (
        message
        == f"{path}:{line_of(TEXT, 'place:  #')}: tasks.place.uncertain: 'wheels'; groups: arm, base, or a list of joints"
    )


def test_a_setting_the_strategy_lacks(tmp_path):
    message, path = bound(tmp_path, "time: ${strategy.lift_time}", "time: ${strategy.lift_duration}")
    line = line_of(TEXT, "time: ${strategy.lift_time}")
    assert message.startswith(
        f"{path}:{line}: ${{strategy.lift_duration}}: strategy.lift_duration is not a setting; strategy has"
    )


def test_a_skill_built_from_python_data_reads_as_the_file_does():
    spec = build_skill(
        {
            "skill": "hold_still",
            "hold": {
                "position": {"impedance": {"M": 1.0, "D": 60.0, "K": 900.0}},
                "angle": {"pi": {"kp": 8.0, "ki": 2.0}},
            },
            "tasks": {"pick": {"f1": "yumi_body", "o2": "link_7_l", "f2": "tcp_l", "controlled": "arm"}},
            "initial": "hold",
            "safe_hold": {"constraints": {"all": "hold"}},
            "states": {
                "hold": {
                    "number": 1,
                    "task": "pick",
                    "constraints": {"all": "hold"},
                    "transitions": [{"when": {"after": 1.0}, "to": "end"}],
                },
                "end": {"number": 2, "task": "pick", "final": True},
            },
        }
    )
    assert list(spec.states) == ["hold", "end"] and spec.states["hold"].transitions[0].when.kind == "after"
    with pytest.raises(SkillError, match=r"^<skill>: hold: 'position' is missing$"):
        build_skill({"skill": "x", "hold": {}, "tasks": {}, "initial": "a", "safe_hold": {}, "states": []})


def test_a_force_of_the_wrong_sign(tmp_path):
    old = 'z: {force: "${-strategy.force_reference_z}"'
    message, path = bound(tmp_path, old, 'z: {force: "${strategy.force_reference_z}"')
    assert message.startswith(
        f"{path}:{line_of(TEXT, old)}: contact_y.constraints.z.force: -5.0 N pulls f2 off the surface"
    )


def test_a_controller_setting_out_of_range(tmp_path):
    old = 'y: {force: "${strategy.hold_force_xy}", M: "${strategy.impedance_mass}"'
    message, path = bound(tmp_path, old, 'y: {force: "${strategy.hold_force_xy}", M: -1.0')
    assert message.startswith(f"{path}:{line_of(TEXT, old)}: contact_x.constraints.y: M:")


def test_a_file_is_read_once_until_it_changes(tmp_path):
    path = tmp_path / "skill.yaml"
    path.write_text(TEXT)
    first = load_skill(path)
    assert load_skill(path) is first  # a campaign's episodes share one reading
    path.write_text(TEXT.replace("skill: pick_and_place", "skill: pick_and_place_edited"))
    assert load_skill(path).name == "pick_and_place_edited"


def test_a_posture_goal_that_is_no_goal_or_has_no_posture_to_set(tmp_path):
    message, where = mistake(tmp_path, "      posture_goal: 0\n", "      posture_goal: 2\n")
    assert message.startswith(f"{where} transport.joint_move.posture_goal: 2; allowed: a goal's index, 0 to 1")
    line = '      - preferred_posture: {posture: "${strategy.posture}", gain: "${strategy.posture_gain}"}\n'
    message, where = mistake(tmp_path, line, "", "posture_goal: 0")
    assert message.startswith(f"{where} transport.joint_move.posture_goal: tasks.place has no preferred_posture")
