"""A skill's state graph as a picture (the paper's Fig. 5 drawn from the file that runs), with matplotlib.

States are laid out in rows in the order they are first reached from the initial state, each box
showing the state's number, name and what it runs; arrows carry the monitor that fires them. Failure
transitions go to the safe hold (dashed), drawn apart, as do the safety monitors' entries.
"""

from __future__ import annotations

import pathlib

from mobitasc.skill.spec import MonitorSpec, SkillSpec, Value


def describe(monitor: MonitorSpec) -> str:
    """A monitor in a few words, for an arrow's label."""
    kind, settings = monitor.kind, monitor.settings
    if kind in ("all", "any"):
        return f" {'and' if kind == 'all' else 'or'} ".join(describe(child) for child in monitor.children)
    if kind == "not":
        return f"not {describe(monitor.children[0])}"
    if "value" in settings and len(settings) == 1:
        return kind.replace("_", " ") if settings["value"] else f"not {kind.replace('_', ' ')}"

    def text(key):
        value = settings[key]
        return _short(value) if isinstance(value, Value) else str(value)

    if kind == "force":
        axis = settings["axis"]
        for key, sign in (("below", "<"), ("above", ">")):
            if key in settings:
                return f"F{axis} {sign} {text(key)}"
        return f"|F{axis} - level| > {text('changes_by')}"
    if kind == "moved":
        return f"|d{settings['output']}| > {text('beyond')}"
    if kind == "at":
        return f"{settings['output']} = {text('value')}"
    if kind == "still":
        return f"still {text('for')} s"
    if kind == "after":
        return f"after {text('seconds')} s"
    return f"{kind} {settings.get('name', '')}".strip()


def _short(value: Value) -> str:
    if value.expression is None:
        return f"{value.raw:g}" if isinstance(value.raw, float) else str(value.raw)
    return value.expression.text.replace("strategy.", "").replace("knowledge.", "")


def layout(spec: SkillSpec, per_row: int = 4) -> dict[str, tuple[int, int]]:
    """Each state's (column, row): in the order the states are first reached from the initial one,
    ``per_row`` a row, every other row right to left, so that one state's successor stands beside it."""
    order = [spec.initial]
    for name in order:
        for transition in spec.states[name].transitions:
            if transition.to is not None and transition.to not in order:
                order.append(transition.to)
    places = {}
    for i, name in enumerate(order):
        row, column = divmod(i, per_row)
        places[name] = (column if row % 2 == 0 else per_row - 1 - column, row)
    return places


def draw(spec: SkillSpec, out: pathlib.Path) -> None:
    """Write the state graph to ``out`` (PNG, SVG or PDF, by its suffix)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyArrowPatch

    places = layout(spec)
    columns = max(c for c, _ in places.values()) + 1
    rows = max(r for _, r in places.values()) + 1
    figure, axis = plt.subplots(figsize=(2.3 * columns + 3.0, 1.6 * rows + 1.0))
    xy = {name: (2.3 * column, -1.6 * row) for name, (column, row) in places.items()}
    xy["safe_hold"] = (2.3 * columns - 0.4, -1.6 * (rows - 1) / 2)
    for name, (x, y) in xy.items():
        state = spec.safe_hold if name == "safe_hold" else spec.states[name]
        runs = state.task or (state.joint_move.task + " (joints)" if state.joint_move else "the running task")
        style = {
            "boxstyle": "round,pad=0.4",
            "fc": "#fde2e2" if name == "safe_hold" else "#e3ecfa" if not state.final else "#e2f5e4",
        }
        axis.text(x, y, f"{state.number}  {name}\n{runs}", ha="center", va="center", fontsize=8, bbox=style, zorder=3)
    for name, state in spec.states.items():
        for transition in state.transitions:
            target = transition.to or "safe_hold"
            (x0, y0), (x1, y1) = xy[name], xy[target]
            back = target != "safe_hold" and abs(places[target][1] - places[name][1]) > 1
            arrow = FancyArrowPatch(
                (x0, y0),
                (x1, y1),
                arrowstyle="-|>",
                mutation_scale=10,
                shrinkA=28,
                shrinkB=28,
                lw=0.8,
                ls="--" if transition.fail is not None else "-",
                color="tab:red" if transition.fail is not None else "0.25",
                connectionstyle=f"arc3,rad={0.35 if back else 0.08}",
                zorder=2,
            )
            axis.add_patch(arrow)
            if transition.fail is None:
                axis.text(
                    (x0 + x1) / 2,
                    (y0 + y1) / 2 + 0.15,
                    describe(transition.when),
                    ha="center",
                    fontsize=6,
                    color="0.2",
                    zorder=4,
                    bbox={"fc": "white", "ec": "none", "pad": 0.5, "alpha": 0.8},
                )
    axis.set_title(
        f"skill {spec.name}: states (number, name, task) and transitions; dashed: to the safe hold", fontsize=9
    )
    axis.set_xlim(-1.3, 2.3 * columns + 0.9)
    axis.set_ylim(-1.6 * (rows - 1) - 0.9, 0.8)
    axis.axis("off")
    figure.tight_layout()
    figure.savefig(out, dpi=130)
    plt.close(figure)
