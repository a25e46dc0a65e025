"""Figures: one colour and line style per arm in every figure, small multiples past 5 arms."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.colors import to_hex

from richpref.experiments.figures import (
    MAX_ARMS_PER_PANEL,
    OKABE_ITO,
    arm_groups,
    arm_style,
    measures_figure,
)
from richpref.paper import MEASURES


def _table(arms: list[str]) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    rows = [
        {"arm": arm, "truth": truth, "seed": 0, "step": step}
        | {m: float(rng.random()) for m in MEASURES}
        for arm in arms
        for truth in range(3)
        for step in range(4)
    ]
    return pd.DataFrame(rows).assign(preset="test")


def _lines(figure) -> dict[str, tuple[str, str]]:
    """Each labelled line's (colour, style), by arm, over every panel."""
    found = {}
    for ax in figure.axes:
        for line in ax.get_lines():
            if not line.get_label().startswith("_"):
                style = (to_hex(line.get_color()), line.get_linestyle())
                assert found.setdefault(line.get_label(), style) == style
    return found


def test_an_arm_has_one_style_from_the_palette_everywhere():
    assert arm_style("comparison")["color"] == OKABE_ITO["blue"]
    assert arm_style("rich")["color"] == OKABE_ITO["vermillion"]
    for arm in ("rich-information_gain", "comparison-betac=5.65", "user-1x-online"):
        assert arm_style(arm) == arm_style(arm)
        assert arm_style(arm)["color"] in OKABE_ITO.values()
    assert "#F0E442" not in OKABE_ITO.values()  # the palette's yellow: too pale on white


def test_many_arms_are_small_multiples_with_the_baseline_in_each():
    arms = ["comparison", *(f"arm-{k}" for k in range(8))]
    groups = arm_groups(arms)
    assert all(g[0] == "comparison" and len(g) <= MAX_ARMS_PER_PANEL for g in groups)
    assert sorted({a for g in groups for a in g}) == sorted(arms)
    assert arm_groups(arms[:4]) == [arms[:4]]
    figure = measures_figure(_table(arms), arms)
    assert len(figure.axes) == 4 * len(groups)
    few = measures_figure(_table(["comparison", "rich", "arm-3"]))
    assert len(few.axes) == 4
    # the same arm is drawn alike in both figures, and as arm_style says
    styles, others = _lines(figure), _lines(few)
    assert {"comparison", "arm-3"} <= set(styles) & set(others)
    for arm, style in others.items():
        assert style[0] == arm_style(arm)["color"].lower()
        assert arm not in styles or styles[arm] == style
