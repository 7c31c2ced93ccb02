"""``mobitasc skill check`` and ``mobitasc skill graph``."""

from mobitasc import cli
from mobitasc.skill.reader import SHIPPED


def test_check_binds_a_shipped_skill(capsys):
    assert cli.main(["skill", "check", "pick_and_place"]) == 0
    assert (
        "skill pick_and_place: 12 states, 18 transitions, tasks pick, place, 3 items; bound to arm_fixed: ok"
        in capsys.readouterr().out
    )


def test_check_refuses_a_bad_file_on_one_line(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text((SHIPPED / "pick_and_place.yaml").read_text().replace("to: contact_z}", "to: contact_w}"))
    assert cli.main(["skill", "check", str(path)]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and error.startswith(f"mobitasc skill: {path}:")
    assert cli.main(["skill", "check", str(tmp_path / "missing.yaml")]) == 2
    assert "no such file; the shipped skills are pick_and_place, slide_along_wall" in capsys.readouterr().err


def test_graph_draws_the_states(tmp_path, capsys):
    out = tmp_path / "graph.svg"
    assert cli.main(["skill", "graph", "slide_along_wall", "--out", str(out)]) == 0
    svg = out.read_text()
    assert "settle" in svg and "safe_hold" in svg
    assert cli.main(["skill", "graph", "slide_along_wall", "--out", str(tmp_path / "graph.txt")]) == 2
    assert "must be .png, .svg or .pdf" in capsys.readouterr().err
