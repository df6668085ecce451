"""The demo report's figures from hand-made inputs: what each draws is read back from
the returned figure (its artists, labels and data), not from pixels."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.text import Text

from controller.demo.figures import (
    NO_CANDIDATE,
    fig_activations,
    fig_bottom_goals,
    fig_counts,
    fig_hierarchy,
    fig_path,
    place_labels,
)
from controller.field import FieldGeometry

BUILDS = [
    {
        "n_modules": 4,
        "ids": [0, 2, 5, 7],
        "goals": [3, 40, 90, 120],
        "counts": [1, 2, 3, 4, 4],
        "count_times_s": [0.0, 10.0, 20.0, 30.0, 40.0],
        "passes": 1,
        "data_s": 40.0,
    },
    {
        "n_modules": 2,
        "ids": [0, 1],
        "goals": [0, 3],
        "counts": [1, 2],
        "count_times_s": [0.0, 5.0],
        "passes": 1,
        "data_s": 5.0,
    },
]


def test_hierarchy_numbers_every_module_by_its_id(tmp_path: Path) -> None:
    fig = fig_hierarchy(BUILDS, tmp_path / "h.png")
    texts = [t.get_text() for t in fig.axes[0].texts]
    for b in BUILDS:
        for mid in b["ids"]:
            assert str(mid) in texts
    assert texts.count("5") == 1 and texts.count("7") == 1  # ids, not positions 0..3


def test_counts_are_on_a_linear_axis_with_the_final_counts_written(tmp_path: Path) -> None:
    builds = [{**BUILDS[0], "n_modules": 57, "counts": [1, 2, 3, 4, 57]}, BUILDS[1]]
    ax = fig_counts(builds, tmp_path / "c.png").axes[0]
    assert ax.get_yscale() == "linear"
    assert ax.get_ylim()[0] == 0
    assert [t.get_text() for t in ax.texts] == ["57", "2"]
    ax.figure.canvas.draw()
    assert 57 in ax.get_yticks() or ax.get_ylim()[1] >= 57


def test_place_labels_never_overlap() -> None:
    pts = [(0.5, 0.1), (0.51, 0.11), (0.49, 0.09), (0.5, 0.12), (0.52, 0.1)]
    w, h = 0.13, 0.05
    spots = place_labels(pts, (w, h))
    for i, (x, y) in enumerate(spots):
        for x2, y2 in spots[i + 1 :]:
            assert x + w <= x2 or x2 + w <= x or y + h <= y2 or y2 + h <= y, (i, spots)
        for px, py in pts:  # no label box over a star
            assert not (x < px < x + w and y < py < y + h)


def test_bottom_goals_over_a_frame_with_labels_and_stars_in_the_legend(tmp_path: Path) -> None:
    grid_n = 9
    targets = [
        {"name": "front", "features": {"wide": [0.5, 0.3], "omni": [0.5, 0.15]}},
        {"name": "near", "features": {"wide": [0.5, 0.32], "omni": [0.51, 0.16]}},
        {"name": "far", "features": {"wide": [0.5, 0.28], "omni": None}},
    ]
    img = np.zeros((60, 80, 3), dtype=np.uint8)
    frames = {"wide": (12, img), "omni": (12, img[:60, :60])}
    goals, ids = BUILDS[0]["goals"], BUILDS[0]["ids"]
    fig = fig_bottom_goals(
        goals,
        grid_n,
        ["wide", "omni"],
        targets,
        tmp_path / "g.png",
        ids=ids,
        frames=frames,
        period_s=1 / 30,
    )
    wide, omni = fig.axes[:2]
    for ax in (wide, omni):
        assert ax.get_xlabel().startswith("u ") and ax.get_ylabel().startswith("v ")
        assert len(ax.get_images()) == 1  # the camera frame behind
        assert "0.4 s (tick 12)" in ax.get_title()
    # the module ids on their goal squares: 3 and 40 on the wide plane (ids 0, 2)
    assert {t.get_text() for t in wide.texts if not t.get_text().isalpha()} == {"0", "2"}
    assert {t.get_text() for t in omni.texts if not t.get_text().isalpha()} == {"5", "7"}
    legend = [t.get_text() for t in wide.get_legend().get_texts()]
    assert {"target front", "target near", "target far"} <= set(legend)
    assert [t.get_text() for t in omni.get_legend().get_texts()].count("target far") == 0
    # target labels drawn apart, in pixels
    fig.canvas.draw()
    for ax in (wide, omni):
        # each label's text (an Annotation's own extent includes its leader line)
        boxes = [Text.get_window_extent(a) for a in ax.texts if a.get_text().isalpha()]
        assert len(boxes) >= 2
        for i, b in enumerate(boxes):
            assert not any(b.overlaps(o) for o in boxes[i + 1 :])


def _task(n: int = 20, reached: int = 12) -> dict[str, Any]:
    ticks = np.arange(n)
    target = np.where(ticks < 5, 1, -1)  # the candidate vanishes after 5 steps
    G = np.linspace(0, 1, n * 4).reshape(n, 4)
    return {
        "ticks": ticks,
        "chosen": np.where(ticks < 8, 1, 0),
        "layers": [
            {"G": G, "active": np.full(n, 5), "target": np.full(n, 2), "q": np.zeros(n)},
            {
                "G": G[:, :2],
                "active": np.where(ticks < 8, 1, -1),
                "target": target,
                "q": np.zeros(n),
            },
        ],
        "poses": {int(k): (-3.0 + 0.3 * k, 0.1 * k, 0.0) for k in range(n + 10)},
    }


def test_activations_have_a_colourbar_integer_id_ticks_and_explain_gaps(tmp_path: Path) -> None:
    fig = fig_activations(_task(), [BUILDS[0]["ids"], BUILDS[1]["ids"]], 0, 0.1, tmp_path / "a.png")
    cbar = [ax for ax in fig.axes if ax.get_ylabel() == "goal activation g"]
    assert len(cbar) == 1
    layer_axes = [ax for ax in fig.axes if ax.get_ylabel().startswith("layer")]
    assert len(layer_axes) == 2
    fig.canvas.draw()
    bottom = next(ax for ax in layer_axes if ax.get_ylabel().startswith("layer 0"))
    ticks = bottom.get_yticks()
    assert np.all(ticks == np.round(ticks))
    shown = [t.get_text() for t in bottom.get_yticklabels() if t.get_text()]
    assert set(shown) <= {"0", "2", "5", "7"} and "5" in shown  # ids, not row numbers
    active = next(ln for ln in bottom.get_lines() if ln.get_label() == "active module")
    assert active.get_markersize() >= 3.5 and active.get_markerfacecolor() == "red"
    assert np.all(active.get_ydata() == 2)  # id 5 is the third row
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any(NO_CANDIDATE.removeprefix("gap: ") in t for t in labels)


def test_path_is_the_whole_phase_coloured_by_layer_with_an_end(tmp_path: Path) -> None:
    task = _task()
    geo = FieldGeometry(9.0, 6.0, 2.0, (4.4, 0.0))
    targets = [
        {"name": "front", "pose": [3.4, 0.0, 0.0]},
        {"name": "near", "pose": [3.6, 0.0, 0.0]},
    ]
    fig = fig_path(task, 0, geo, targets, [-3.0, 0.0, 0.0], 12, tmp_path / "p.png")
    ax = fig.axes[0]
    by = {ln.get_label(): ln for ln in ax.get_lines()}
    assert {"layer 0 chosen", "layer 1 chosen", "start", "end of the phase"} <= set(by)
    assert "target reached (tick 12)" in by
    # past the reach tick: the path goes on to the last pose
    xs = np.concatenate(
        [
            ln.get_xdata()
            for ln in ax.get_lines()
            if "chosen" in str(ln.get_label()) or ln.get_label().startswith("_child")
        ]
    )
    assert xs.max() >= -3.0 + 0.3 * 29 - 1e-9
    assert by["end of the phase"].get_xdata()[0] == -3.0 + 0.3 * 29
    # the legend outside the axes, so it covers no start
    assert ax.get_legend().get_bbox_to_anchor().x0 > ax.get_window_extent().x1 - 1
