"""The evaluation's figures and Wilson intervals, from a hand-made evaluation document
(the figures read only the JSON; the episodes are tested in test_evaluate.py)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from controller.evaluation.report import (
    fig_distance,
    fig_paths,
    fig_success,
    fig_times,
    table_markdown,
)
from controller.evaluation.stats import rate_text, wilson


def test_wilson_known_values() -> None:
    # values from the closed form (Brown, Cai & DasGupta 2001, z = 1.96)
    assert wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert wilson(49, 50) == pytest.approx((0.8950, 0.9965), abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)
    for k in range(21):
        lo, hi = wilson(k, 20)
        assert 0.0 <= lo <= k / 20 <= hi <= 1.0
    with pytest.raises(ValueError):
        wilson(3, 2)
    assert rate_text(4, 4) == "100 % (51-100)"


def _doc(results: dict[str, list[bool]]) -> dict[str, Any]:
    runs = []
    for strat, ok in results.items():
        res = [
            {
                "success": s,
                "time_s": 5.0 + i if s else 20.0,
                "distance_m": 5.0 + 0.5 * i,
                "start": [-3.0, -2.0 + i, 3.0],
                "path": [[-3.0, -2.0 + i], [0.0, -1.0 + i], [3.0, i * 0.1]],
            }
            for i, s in enumerate(ok)
        ]
        n, k = len(ok), sum(ok)
        runs.append(
            {
                "target": "front",
                "strategy": strat,
                "n": n,
                "successes": k,
                "success_rate": k / n,
                "time_mean_s": None,
                "time_median_s": None,
                "results": res,
            }
        )
    return {
        "runs": runs,
        "settings": {
            "starts": len(next(iter(results.values()))),
            "main_target": "front",
            "min_distance_m": 5.0,
            "seed": 0,
            "max_s": 20.0,
            "theta_q": 0.5,
        },
        "hierarchy": {"module_counts": [5, 2, 1]},
        "world": {"field_m": [9.0, 6.0], "goal_width_m": 2.0, "goal_xy": [4.4, 0.0]},
        "targets": {"front": {"pose": [3.4, 0.0, 0.0]}},
    }


DOC = _doc({"layered": [True, True, False, True], "bottom": [True, False, False, False]})


def test_success_bars_have_one_label_per_row_and_wilson_intervals() -> None:
    fig = fig_success(DOC)
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_yticklabels()]
    assert labels == ["front: layered", "front: bottom layer only"]
    # horizontal bars: the labels are rows on the y axis, one per bar, so they never
    # overlap however many runs there are
    ys = [t.get_position()[1] for t in ax.get_yticklabels()]
    assert len(set(ys)) == len(ys)
    fig.draw_without_rendering()  # runs the layout (a bare Figure's canvas draws nothing)
    boxes = [t.get_window_extent() for t in ax.get_yticklabels()]
    assert not boxes[0].overlaps(boxes[1])
    # the error bars span each rate's Wilson interval
    seg = ax.collections[-1].get_segments()  # the errorbar's line collection
    spans = sorted((round(s[0][0], 6), round(s[1][0], 6)) for s in seg)
    want = sorted(
        (round(100 * lo, 6), round(100 * hi, 6)) for lo, hi in (wilson(3, 4), wilson(1, 4))
    )
    assert spans == want
    texts = [t.get_text() for t in ax.texts]
    assert any(t.startswith("3/4") for t in texts) and any(t.startswith("1/4") for t in texts)


def test_path_axes_have_units_and_mark_start_and_end() -> None:
    fig = fig_paths(DOC)
    for ax in fig.axes:
        assert ax.get_xlabel() == "x (m), towards the goal"
        assert ax.get_ylabel() == "y (m)"
        ends = [ln for ln in ax.get_lines() if ln.get_marker() == "x"]
        assert len(ends) == 4  # one end per drawn episode


def test_time_and_distance_figures_label_units_and_intervals() -> None:
    ax = fig_times(DOC).axes[0]
    assert "(s)" in ax.get_xlabel()
    assert [t.get_text() for t in ax.get_yticklabels()] == [
        "front: layered (3)",
        "front: bottom layer only (1)",
    ]
    ax = fig_distance(DOC).axes[0]
    assert ax.get_xlabel() == "start distance to the goal (m)"
    # one error bar per bin with a start: each strategy's containers hold their bars
    bars = [c for c in ax.containers]
    assert len(bars) == 2
    for c in bars:
        data_line, _caps, (bar_lines,) = c.lines
        rates = data_line.get_ydata()
        for r, segment in zip(rates, bar_lines.get_segments(), strict=True):
            lo, hi = segment[0][1], segment[1][1]
            assert lo <= r <= hi
            assert any(
                math.isclose(lo, 100 * wilson(k, n)[0], abs_tol=1e-6)
                and math.isclose(hi, 100 * wilson(k, n)[1], abs_tol=1e-6)
                for n in (1, 2)
                for k in range(n + 1)
            )


def test_table_gives_every_rate_its_interval() -> None:
    md = table_markdown(DOC)
    assert "| front | layered | 3/4 | 75 % (30-95) |" in md
    assert "| front | bottom layer only | 1/4 | 25 % (5-70) |" in md
    assert np.isfinite(wilson(3, 4)[0])


def test_layer_paths_are_coloured_by_the_layer_in_control_and_black_for_the_hold() -> None:
    from matplotlib.colors import to_rgba

    from controller.evaluation.report import fig_layers, path_levels

    doc = _doc({"layered": [True]})
    doc["settings"]["period_s"] = 0.1
    res = doc["runs"][0]["results"][0]
    # path points every 5 ticks (0.5 s): layer 1 for 0-0.5 s, layer 0 to 1.0 s, the hold after
    res["path"] = [*res["path"], [3.3, 0.1]]
    res.update(ticks=17, level_spans=[[0.0, 0.5, 1], [0.5, 1.0, 0], [1.0, 1.7, -2]])
    assert path_levels(res, 0.1, 5) == [1, 0, -2, -2]
    fig = fig_layers(doc)
    ax = fig.axes[0]
    segs = [
        ln
        for ln in ax.get_lines()
        if ln.get_marker() in ("None", "", None) and len(ln.get_xdata()) == 2
    ]
    colours = [to_rgba(ln.get_color()) for ln in segs if ln.get_linewidth() == 1.4]
    # segment k drawn in point k's layer, the hold law's in black
    assert colours == [to_rgba("C1"), to_rgba("C0"), to_rgba("k")]
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == ["layer 0", "layer 1", "hold law"]
    assert ax.get_xlabel() == "x (m), towards the goal"
