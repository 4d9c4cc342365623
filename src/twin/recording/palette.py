"""Named line colours of the recordings' charts, and the colour key a chart's title carries.

Rerun draws a time-series chart's legend box over its data (and cuts it off in a short chart), so
every chart hides it and its title names the colour of each of its series instead ("x red, z
blue"); `key` writes that list, `HIDDEN_LEGEND` hides the box.
"""

from __future__ import annotations

import os.path

import rerun.blueprint as rrb

LINE_RED = (220, 60, 40)
LINE_BLUE = (40, 110, 220)
LINE_GREY = (90, 90, 90)
LIGHT_GREY = (150, 150, 150)
ORANGE = (230, 150, 0)
GREEN = (0, 160, 90)
PURPLE = (120, 60, 160)
TEAL = (20, 150, 160)
SPRING_COLORS = [(40, 160, 60), (120, 200, 80), (20, 110, 40), (80, 150, 50)]  # greens
DAMPER_COLORS = [(200, 120, 20), (240, 170, 60), (150, 80, 10), (190, 130, 40)]  # oranges
FOOT_COLORS = [(LINE_RED, "red"), (LINE_BLUE, "blue"), (GREEN, "green"), (ORANGE, "orange"), (PURPLE, "purple"),
               (LINE_GREY, "grey")]
CONTROL_COLORS = [(PURPLE, "purple"), (TEAL, "teal"), (ORANGE, "orange"), (LINE_BLUE, "blue")]
HIDDEN_LEGEND = rrb.PlotLegend(visible=False)


def key(*pairs: tuple[str, str]) -> str:
    """A chart's colour key for its title: key(("x", "red"), ("z", "blue")) is "x red, z blue"."""
    return ", ".join(f"{name} {colour}" for name, colour in pairs)


def short(labels: list[str]) -> list[str]:
    """foot1, foot2, ... as foot1, 2, ...: the names after the first without the prefix they share
    with it, where what is left is a number (a title's room is short)."""
    prefix = os.path.commonprefix(labels) if len(labels) > 1 else ""
    if prefix and all(x[len(prefix):].isdigit() for x in labels):
        return labels[:1] + [x[len(prefix):] for x in labels[1:]]
    return list(labels)
