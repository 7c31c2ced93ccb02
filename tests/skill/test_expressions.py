"""Skill expressions: Python's own arithmetic in the order written, and only what is allowed."""

import math

import pytest

from mobitasc.skill.expressions import Expression, ExpressionError, Template, expression_of


class Settings:
    lift_time = 1.0
    posture = (0.1, 0.2)


def test_an_expression_computes_what_python_computes_bit_for_bit():
    context = {"a": 0.1, "b": 0.2, "c": 0.3, "s": Settings()}
    expression = Expression("a + b + (c - a) * 2 / 3", ["a", "b", "c", "s"])
    assert expression(context) == 0.1 + 0.2 + (0.3 - 0.1) * 2 / 3
    assert Expression("s.posture[1] + max(a, b) if a < b else -1", ["a", "b", "s"])(context) == 0.2 + 0.2
    assert Expression("[a, -b, pi]", ["a", "b"])(context) == [0.1, -0.2, math.pi]
    assert expression.roots == {"a", "b", "c"}
    assert Expression("s.lift_time", ["s"]).attributes == {("s", "lift_time")}


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("import os", "is not an expression"),
        ("open('x')", "only these functions may be called"),
        ("a.__class__", "'__class__' is not a setting"),
        ("'text'", "only numbers may be written as constants"),
        ("[x for x in a]", "ListComp is not allowed"),
        ("a[1:2]", "slices are not allowed"),
        ("lambda: 1", "Lambda is not allowed"),
        ("b + 1", "unknown name 'b'"),
        ("max(a, key=abs)", "functions take no keyword arguments"),
    ],
)
def test_what_is_not_allowed_is_refused_with_why(text, why):
    with pytest.raises(ExpressionError, match=why.replace("(", r"\(").replace("[", r"\[")):
        Expression(text, ["a"])


def test_a_template_formats_its_parts():
    template = Template("no can within ${abs(d):.3f} m after ${t} s", ["d", "t"])
    assert template({"d": -0.1234567, "t": 2.5}) == "no can within 0.123 m after 2.5 s"


def test_only_a_whole_dollar_brace_scalar_is_an_expression():
    assert expression_of("${a * 2}", ["a"])({"a": 3}) == 6
    assert expression_of("a * 2", ["a"]) is None and expression_of(2.0, ["a"]) is None
