"""The demo's bottom-goals figure (paper figs. 7-8): the bottom modules' goals and the
targets on each camera's image plane over a frame of the task's log, with labels that
do not overlap (:func:`place_labels`)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from controller.learning.contrib import node_positions

log = logging.getLogger(__name__)


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def place_labels(
    points: list[tuple[float, float]], size: tuple[float, float]
) -> list[tuple[float, float]]:
    """Lower-left corners for labels of ``size`` (w, h, data units) near each point,
    none overlapping another label or a point: the first free of 8 positions around the
    point at growing distance (greedy, in the points' order)."""
    w, h = size
    boxes: list[tuple[float, float, float, float]] = []

    def free(x: float, y: float) -> bool:
        if any(x < b[2] and b[0] < x + w and y < b[3] and b[1] < y + h for b in boxes):
            return False
        return not any(
            x - 0.01 < px < x + w + 0.01 and y - 0.01 < py < y + h + 0.01 for px, py in points
        )

    out = []
    for px, py in points:
        spot = (px + 0.02, py + 0.02)
        found = False
        for r in (k * h for k in (0.4, 1.0, 1.8, 2.8, 4.0, 5.4)):
            for dx, dy in (
                (r, r),
                (r, -r - h),
                (-r - w, r),
                (-r - w, -r - h),
                (r, -h / 2),
                (-r - w, -h / 2),
                (-w / 2, r),
                (-w / 2, -r - h),
            ):
                if free(px + dx, py + dy):
                    spot, found = (px + dx, py + dy), True
                    break
            if found:
                break
        boxes.append((spot[0], spot[1], spot[0] + w, spot[1] + h))
        out.append(spot)
    return out


def fig_bottom_goals(
    goals: list[int],
    grid_n: int,
    cams: list[str],
    targets: list[dict[str, Any]],
    path: Path,
    ids: list[int] | None = None,
    frames: dict[str, tuple[int, np.ndarray]] | None = None,
    period_s: float = 0.0,
    positions: list[tuple[str, float, float] | None] | None = None,
) -> Any:
    """The bottom modules' goals (numbered by module id) and the target states on each
    camera's image plane, over a frame of that camera (``frames``: camera -> (tick,
    RGB image), paper figs. 7-8). ``positions`` (``BottomConfig.positions``) places the
    states of a polar or range-product omni grid; without it every camera's block is
    the square ``grid_n x grid_n`` one. Returns the figure."""
    plt = _plt()
    fig, axes = plt.subplots(1, len(cams), figsize=(6 * len(cams), 5.6))
    axes = np.atleast_1d(axes)
    if positions is None:
        positions = node_positions(cams, grid_n)
    where = {i: p for i, p in enumerate(positions) if p is not None}
    ids = list(range(len(goals))) if ids is None else ids
    tcol = {t["name"]: f"C{k + 1}" for k, t in enumerate(targets)}
    for ax, cam in zip(axes, cams, strict=True):
        title = f"{cam} camera image plane"
        if frames and cam in frames:
            tick, img = frames[cam]
            ax.imshow(img, extent=(0, 1, 1, 0), zorder=0, alpha=0.8)
            title += f"\nbehind: the task's frame at {tick * period_s:.1f} s (tick {tick})"
        reps = [(u, v) for name, u, v in where.values() if name == cam]
        ax.scatter(
            [p[0] for p in reps],
            [p[1] for p in reps],
            s=6,
            color="0.6",
            label="representative states",
        )
        mine = [
            (mid, where[g][1], where[g][2])
            for mid, g in zip(ids, goals, strict=True)
            if g in where and where[g][0] == cam
        ]
        ax.scatter(
            [u for _, u, _ in mine],
            [v for _, _, v in mine],
            s=130,
            marker="s",
            facecolor="#ffe066",
            edgecolor="k",
            zorder=3,
            label=f"a bottom module's goal, its id ({len(mine)})",
        )
        for mid, u, v in mine:
            ax.text(
                u,
                v,
                str(mid),
                ha="center",
                va="center",
                fontsize=6,
                zorder=4,
            )
        seen = [
            (t["name"], t["features"][cam]) for t in targets if t["features"].get(cam) is not None
        ]
        longest = max((len(n) for n, _ in seen), default=1)
        spots = place_labels([(uv[0], uv[1]) for _, uv in seen], (0.02 * longest + 0.03, 0.06))
        for (name, uv), (lx, ly) in zip(seen, spots, strict=True):
            ax.scatter(
                [uv[0]],
                [uv[1]],
                marker="*",
                s=220,
                color=tcol[name],
                edgecolor="k",
                zorder=5,
                label=f"target {name}",
            )
            # v grows down here: the box [ly, ly + h] has its top edge on screen at ly
            ax.annotate(
                name,
                uv,
                xytext=(lx, ly),
                ha="left",
                va="top",
                fontsize=8,
                zorder=6,
                arrowprops={"arrowstyle": "-", "color": "0.2", "lw": 0.6},
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "alpha": 0.85},
            )
        ax.set_xlim(-0.05, 1.05)
        ax.set_ylim(1.05, -0.05)  # v down, as in the image
        ax.set_aspect("equal")
        ax.set_xlabel("u (normalised image x, right)")
        ax.set_ylabel("v (normalised image y, down)")
        ax.set_title(title, fontsize=10)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), fontsize=8, ncols=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


def task_frames(
    outd: Path, run: dict[str, Any], summ: dict[str, Any], cams: list[str]
) -> dict[str, tuple[int, np.ndarray]]:
    """A frame of each camera from the task's log, to draw the goals over: the one at
    the tick the target was reached (the goal in view), else the last; none without
    a task log or camera channels."""
    from controller.mcaplog.plot import camera_frames

    task = next((p for p in run["phases"] if p["name"] == "task"), None)
    if task is None:
        return {}
    t = summ.get("task") or {}
    tick = (
        None
        if t.get("time_s") is None
        else t["start_tick"] + round(t["time_s"] / float(run["config"]["hal"]["period_s"]))
    )
    try:
        return camera_frames(
            outd / task["log"],
            str(run["config"]["robot"]["id"]),
            tuple(cams),
            None if tick is None else dict.fromkeys(cams, tick),
        )
    except Exception as e:  # the figure goes without its image, saying so in the log
        log.warning("no camera frame from the task's log (%s)", e)
        return {}
