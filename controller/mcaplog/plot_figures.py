"""The figures of ``strata log plot`` (:mod:`controller.mcaplog.plot` reads the log and
writes them): one ``fig_*(data) -> Figure`` per PNG, matplotlib's object API only (no
pyplot state), so they can be drawn in any thread.
"""

from __future__ import annotations

import logging
from collections import defaultdict
from typing import Any

import numpy as np

from controller import messages
from controller.field import draw_field, field_geometry
from controller.mcaplog.plot import _DPI, LogData, bottom_goals, loaded_from, state_to_image

log = logging.getLogger(__name__)

_CAM_COLOURS = {"goal": "#c9a000", "ball": "#e8590c"}


def _figure(
    nrows: int = 1, ncols: int = 1, *, size: tuple[float, float], **kw: Any
) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    # Figure() directly (not pyplot): no global state, no GUI backend, thread-safe.
    fig = Figure(figsize=size, dpi=_DPI, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _no_data(ax: Any, what: str) -> None:
    ax.text(
        0.5,
        0.5,
        f"no {what} in this log",
        ha="center",
        va="center",
        transform=ax.transAxes,
        color="0.4",
    )


def fig_path(data: LogData) -> Any:
    poses = data.msgs["sim/pose"]
    fig, axes = _figure(size=(8.0, 5.8))
    ax = axes[0][0]
    geo = field_geometry(data.config)
    if geo is not None:
        draw_field(ax, geo, goal_lw=7.0)
    if poses:
        rx = np.array([m.robot.x for m in poses])
        ry = np.array([m.robot.y for m in poses])
        yaw = np.array([m.robot.yaw for m in poses])
        bx = np.array([m.ball.x for m in poses])
        by = np.array([m.ball.y for m in poses])
        t = data.times("sim/pose")
        ax.plot(bx, by, color="#e8590c", lw=1.2, ls="--", label="ball")
        ax.plot(bx[-1], by[-1], "o", color="#e8590c", ms=6)
        pts = ax.scatter(rx, ry, c=t, cmap="viridis", s=4, zorder=3)
        ax.plot(rx, ry, color="0.5", lw=0.6, zorder=2, label="robot (colour: time)")
        # heading arrows (0.25 m long) about every 15th of the run: shows the turning
        step = max(1, len(rx) // 15)
        ax.quiver(
            rx[::step],
            ry[::step],
            np.cos(yaw[::step]),
            np.sin(yaw[::step]),
            angles="xy",
            scale_units="xy",
            scale=4.0,
            width=0.003,
            color="0.15",
            zorder=4,
        )
        ax.plot(rx[0], ry[0], "s", color="k", ms=7, label="robot start", zorder=5)
        ax.plot(rx[-1], ry[-1], "^", color="k", ms=8, label="robot end", zorder=5)
        fig.colorbar(pts, ax=ax, label="robot time [s]", shrink=0.6, location="bottom")
        if geo is None:
            ax.margins(0.1)
    else:
        _no_data(ax, "sim/pose messages")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (towards the goal)")
    ax.set_ylabel("y [m] (left)")
    ax.grid(alpha=0.3)
    # outside the field, so it covers neither the start nor the path
    fig.legend(*ax.get_legend_handles_labels(), loc="outside right upper", fontsize=8)
    ax.set_title(data.title("Robot and ball on the field (sim/pose)"), fontsize=10)
    return fig


def fig_wheels(data: LogData) -> Any:
    states, cmds = data.msgs["wheels/state"], data.msgs["wheels/command"]
    fig, axes = _figure(2, 1, size=(9.0, 5.6), sharex=True)
    limit = next((m.torque_limit_nm for m in states if m.torque_limit_nm > 0), None)
    if limit is None:
        limit = float(data.config.get("hal", {}).get("drive", {}).get("torque_limit_nm", 1.0))
    ts, tc = data.times("wheels/state"), data.times("wheels/command")
    for ax, side in zip(axes[:, 0], ("left", "right"), strict=True):
        if cmds:
            # drawn wide and pale under the applied torque: where they agree, both show
            ax.step(
                tc,
                [getattr(m, side) * limit for m in cmds],
                where="post",
                color="#74a9cf",
                lw=3.5,
                alpha=0.7,
                label=f"command x limit ({limit:g} N m)",
            )
        if states:
            ax.plot(
                ts,
                [getattr(m, side).torque_nm for m in states],
                color="#d62728",
                lw=1.0,
                label="applied (wheels/state)",
            )
        if not cmds and not states:
            _no_data(ax, "wheel messages")
        ax.axhline(0, color="0.6", lw=0.6)
        ax.set_ylabel(f"{side} wheel torque [N m]")
        ax.set_ylim(-1.15 * limit, 1.45 * limit)  # room for the legend
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, ncols=2)
    axes[1, 0].set_xlabel("robot time [s]")
    axes[0, 0].set_title(data.title("Wheel torques: commanded and applied"), fontsize=10)
    return fig


#: the drive telemetry a CAN backend measures (ODrive 0.6: Get_Bus_Voltage_Current,
#: Get_Temperature), per wheel in ``wheels/state``; 0 where it was not measured
#: (plain proto3 doubles: the simulator sets none of them)
TELEMETRY = (
    ("bus_voltage_v", "bus voltage [V]"),
    ("bus_current_a", "bus current [A]"),
    ("motor_temp_c", "motor temperature [°C]"),
    ("fet_temp_c", "FET temperature [°C]"),
)


def has_telemetry(states: list[Any]) -> bool:
    """Whether any wheel state carries drive telemetry (a CAN run's log)."""
    return any(getattr(getattr(m, side), f) != 0.0 for m in states for side in ("left", "right") for f, _ in TELEMETRY)  # fmt: skip


def fig_drive(data: LogData) -> Any:
    """The drives' bus voltage and current and their motor and FET temperatures over
    time, per wheel, read at the backend's low rate (``can.telemetry_period_s``)."""
    states = data.msgs["wheels/state"]
    ts = data.times("wheels/state")
    fig, axes = _figure(len(TELEMETRY), 1, size=(9.0, 7.2), sharex=True)
    for ax, (field_name, label) in zip(axes[:, 0], TELEMETRY, strict=True):
        for side, colour in (("left", "#1f77b4"), ("right", "#d62728")):
            v = np.array([getattr(getattr(m, side), field_name) for m in states], dtype=float)
            keep = v != 0.0  # not measured at that tick
            if keep.any():
                ax.plot(ts[keep], v[keep], ".-", ms=3, lw=1.0, color=colour, label=f"{side} drive")
        if not ax.lines:
            _no_data(ax, label.split(" [")[0])
        else:
            ax.legend(loc="upper right", fontsize=8, ncols=2)
        ax.set_ylabel(label, fontsize=9)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    axes[0, 0].set_title(data.title("Drive telemetry (wheels/state)"), fontsize=10)
    return fig


def _blob_series(goals: list[Any], name: str) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) of one blob field, NaN where it is not visible (so lines break there)."""
    u = np.array([getattr(m, name).u if getattr(m, name).visible else np.nan for m in goals])
    v = np.array([getattr(m, name).v if getattr(m, name).visible else np.nan for m in goals])
    return u, v


def fig_vision_time(data: LogData) -> Any:
    goals = data.msgs["vision/goal"]
    t = data.times("vision/goal")
    fig, axes = _figure(2, 2, size=(10.0, 6.0), sharex=True, sharey=True)
    for row, cam in enumerate(messages.CAMERAS):
        for col, coord in enumerate(("u", "v")):
            ax = axes[row, col]
            if not goals:
                _no_data(ax, "vision/goal messages")
            for obj in ("goal", "ball"):
                u, v = _blob_series(goals, f"{obj}_{cam}")
                series = u if coord == "u" else v
                seen = int(np.count_nonzero(~np.isnan(series)))
                ax.plot(
                    t,
                    series,
                    ".-",
                    ms=2,
                    lw=0.8,
                    color=_CAM_COLOURS[obj],
                    label=f"{obj} (seen {seen}/{len(goals)})",
                )
            ax.set_ylim(-0.03, 1.03)
            ax.grid(alpha=0.3)
            ax.set_ylabel(f"{cam}: {coord} [0-1, {'right' if coord == 'u' else 'down'}]")
            ax.legend(loc="upper right", fontsize=7)
    for col in range(2):
        axes[1, col].set_xlabel("robot time [s]")
    fig.suptitle(data.title("Vision centroids per camera over time (vision/goal)"), fontsize=10)
    return fig


def _image_aspect(cfg: dict[str, Any]) -> dict[str, float]:
    """Height / width of each camera's image, so the planes are drawn undistorted."""
    aspect = {"wide": 0.75, "omni": 1.0}
    geo_world = None
    try:
        from sim_backend.config import load_world

        geo_world = load_world((cfg.get("sim") or {}).get("world") or None)
    except Exception:  # only the drawing's proportions depend on it
        log.debug("no world config for the image aspect", exc_info=True)
    if geo_world is not None:
        wide = geo_world.cameras.wide
        aspect["wide"] = wide.height / wide.width
    return aspect


def _image_axes(ax: Any, cam: str, aspect: float, title: str = "") -> None:
    ax.set_xlim(0, 1)
    ax.set_ylim(1, 0)  # v down, as in the image
    ax.set_box_aspect(aspect)
    ax.set_xlabel("u (normalised, right)")
    ax.set_ylabel("v (normalised, down)")
    ax.set_title(title or f"{cam} camera image plane", fontsize=9)


def fig_vision_image(data: LogData) -> Any:
    goals = data.msgs["vision/goal"]
    t = data.times("vision/goal")
    aspect = _image_aspect(data.config)
    fig, axes = _figure(1, 2, size=(10.5, 4.8))
    sc = None
    for col, cam in enumerate(messages.CAMERAS):
        ax = axes[0, col]
        for obj, marker in (("goal", "o"), ("ball", "x")):
            u, v = _blob_series(goals, f"{obj}_{cam}")
            ok = ~np.isnan(u)
            if obj == "goal":
                sc = ax.scatter(
                    u[ok],
                    v[ok],
                    c=t[ok],
                    cmap="viridis",
                    s=10,
                    marker=marker,
                    vmin=t.min() if len(t) else 0,
                    vmax=t.max() if len(t) else 1,
                    label=f"goal ({int(ok.sum())})",
                )
            else:
                ax.scatter(
                    u[ok],
                    v[ok],
                    color=_CAM_COLOURS["ball"],
                    s=10,
                    marker=marker,
                    alpha=0.6,
                    label=f"ball ({int(ok.sum())})",
                )
        if not goals:
            _no_data(ax, "vision/goal messages")
        _image_axes(ax, cam, aspect[cam])
        ax.grid(alpha=0.3)
        ax.legend(loc="center", fontsize=8)  # the middle is where the omni ring is not
    if sc is not None:
        fig.colorbar(sc, ax=axes[0, :].tolist(), label="robot time [s] (goal)", shrink=0.8)
    fig.suptitle(data.title("Vision centroids over each image plane (vision/goal)"), fontsize=10)
    return fig


def _module_colour(i: int) -> Any:
    from matplotlib import colormaps

    return colormaps["tab20"](i % 20)


def fig_activations(data: LogData) -> Any:
    acts = data.msgs["learner/activations"]
    t = data.times("learner/activations")
    layers = sorted({la.layer for m in acts for la in m.layers})
    fig, axes = _figure(len(layers), 1, size=(10.0, 2.8 * len(layers) + 0.8), sharex=True)
    dt = data.period_s
    for ax, layer in zip(axes[:, 0], layers, strict=True):
        # per message: this layer's record (a layer may be missing in early messages)
        recs = [next((la for la in m.layers if la.layer == layer), None) for m in acts]
        n = max((len(r.goal_activation) for r in recs if r is not None), default=0)
        g = np.full((len(acts), n), np.nan)
        active = np.full(len(acts), -1)
        q = np.full(len(acts), np.nan)
        for k, r in enumerate(recs):
            if r is None:
                continue
            g[k, : len(r.goal_activation)] = r.goal_activation
            active[k] = r.active_module
            q[k] = r.q_active if r.active_module >= 0 else np.nan
        for j in range(n):
            ax.plot(t, g[:, j], lw=1.0, color=_module_colour(j), label=f"{j}" if n <= 20 else None)
        ax.plot(t, q, ls=":", color="k", lw=1.0, label="Q of active")
        # the active module as bar segments above the lines (paper figs. 9-11)
        runs: dict[int, list[tuple[float, float]]] = defaultdict(list)
        start = 0
        for k in range(1, len(active) + 1):
            if k == len(active) or active[k] != active[start]:
                if active[start] >= 0:
                    runs[int(active[start])].append((t[start], t[k - 1] - t[start] + dt))
                start = k
        for j, segs in runs.items():
            ax.broken_barh(segs, (1.06, 0.06), color=_module_colour(j))
            for x0, w in segs:
                if w > 0.04 * max(t[-1] - t[0], dt):
                    ax.text(x0 + w / 2, 1.15, str(j), ha="center", va="bottom", fontsize=7)
        ax.set_ylim(-0.03, 1.25)
        ax.set_ylabel(f"layer {layer}\ngoal activation [0-1]")
        ax.grid(alpha=0.3)
        if n <= 20:
            ax.legend(
                loc="center left",
                bbox_to_anchor=(1.0, 0.5),
                fontsize=7,
                title="module",
                title_fontsize=7,
            )
    axes[-1, 0].set_xlabel("robot time [s]")
    axes[0, 0].set_title(
        data.title("Goal-state activations per layer; bars: active module"), fontsize=10
    )
    return fig


def fig_goals(data: LogData) -> Any:
    events = data.msgs["learner/events"]
    goals = bottom_goals(events)
    source = loaded_from(events)
    aspect = _image_aspect(data.config)
    fig, axes = _figure(1, 2, size=(10.5, 4.9))
    reps: dict[str, list[tuple[float, float]]] = defaultdict(list)
    for place in data.positions:
        if place is not None:
            reps[place[0]].append((place[1], place[2]))
    per_cam: dict[str, list[tuple[int, float, float]]] = defaultdict(list)
    for module, state in sorted(goals.items()):
        cam, u, v = state_to_image(state, data.grid_n, data.cameras, data.positions)
        per_cam[cam].append((module, u, v))
    for col, cam in enumerate(messages.CAMERAS):
        ax = axes[0, col]
        title = ""
        if cam in data.frames:
            tick, img = data.frames[cam]
            # the image spans [0, 1] x [0, 1] in normalised (u, v), v down
            ax.imshow(img, extent=(0, 1, 1, 0), zorder=0, alpha=0.85, aspect="auto")
            title = f"{cam} camera, behind: its frame at {tick * data.period_s:.1f} s (tick {tick})"
        here = reps.get(cam, [])
        ax.scatter(
            [p[0] for p in here],
            [p[1] for p in here],
            s=6,
            color="0.75",
            label="representative states",
        )
        pts = per_cam.get(cam, [])
        if pts:
            ax.scatter(
                [p[1] for p in pts],
                [p[2] for p in pts],
                s=160,
                facecolor="#ffe066",
                edgecolor="k",
                zorder=3,
                label=f"goal of a module, its id ({len(pts)})",
            )
            for module, u, v in pts:
                ax.text(u, v, str(module), ha="center", va="center", fontsize=7, zorder=4)
        _image_axes(ax, cam, aspect[cam], title)
        ax.set_xlim(-0.07, 1.07)
        ax.set_ylim(1.07, -0.07)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), fontsize=8, ncols=2)
    if not goals:
        fig.text(
            0.5,
            0.5,
            "no bottom-layer goals in this log: they are in the log of the run that built "
            "layer 0\n(its add / move / delete events) or, for a run that loads its hierarchy, "
            "in its hierarchy_loaded events",
            ha="center",
            va="center",
            fontsize=9,
            bbox={"facecolor": "white", "alpha": 0.9},
        )
    where = f"loaded from {source}" if source else "from learner/events"
    fig.suptitle(
        data.title(f"Bottom-layer modules' goal states ({len(goals)} modules, {where})"),
        fontsize=10,
    )
    return fig
