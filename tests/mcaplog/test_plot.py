"""``strata log plot``: PNGs from a real run's log, and the learner's plots from a log
holding learner messages, with their content checked against the log."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.image import imread
from mcap.writer import Writer

from controller import messages
from controller.mcaplog.errors import LogFileError, LogFormatError, LogTruncatedError
from controller.mcaplog.plot import (
    bottom_goals,
    camera_frames,
    field_geometry,
    goal_ticks,
    load_log,
    loaded_from,
    make_figures,
    plot_log,
    state_to_image,
)
from controller.mcaplog.reader import iter_decoded
from controller.run import PACKAGE_ROOT, peer_env
from sim_backend.world import load_world
from tests.mcaplog.conftest import RUN_SEED, RUN_TICKS
from tests.mcaplog.learner_log import FINAL_BOTTOM_GOALS, LAYER_SIZES, write_learner_log

RUN_PNGS = ["log_path.png", "log_wheels.png", "log_vision_time.png", "log_vision_image.png"]


def _line(ax, label: str):  # noqa: ANN001, ANN202 - matplotlib objects
    hits = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(hits) == 1, [ln.get_label() for ln in ax.get_lines()]
    return hits[0]


def test_plot_writes_every_png_of_a_real_run(run_log: Path, tmp_path: Path) -> None:
    files = plot_log(run_log, tmp_path / "png")
    assert [f.name for f in files] == RUN_PNGS
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f
        assert f.stat().st_size > 20_000, (f, f.stat().st_size)
        img = imread(f)
        assert img.shape[0] > 400 and img.shape[1] > 700, (f, img.shape)
        # not a blank canvas: a good share of the pixels is not white
        assert (img[..., :3] < 0.9).any(axis=2).mean() > 0.02, f


def test_path_plot_shows_the_logged_path_inside_the_field(run_log: Path) -> None:
    data = load_log(run_log)
    assert data.seed == RUN_SEED and data.ticks == RUN_TICKS
    world = load_world(None)
    hx, hy = world.field.length_m / 2, world.field.width_m / 2
    fig = make_figures(data)["path"]
    ax = fig.axes[0]
    assert "seed 7" in ax.get_title() and run_log.name in ax.get_title()
    assert ax.get_xlabel().startswith("x [m]") and ax.get_ylabel().startswith("y [m]")
    walls = _line(ax, "field walls")
    assert sorted(set(walls.get_xdata())) == [-hx, hx] and sorted(set(walls.get_ydata())) == [
        -hy,
        hy,
    ]
    goal = _line(ax, "goal")
    g = world.goal.width_m / 2
    assert list(goal.get_xdata()) == [hx, hx] and list(goal.get_ydata()) == [-g, g]
    robot = _line(ax, "robot (colour: time)")
    x, y = np.asarray(robot.get_xdata()), np.asarray(robot.get_ydata())
    poses = [m.message.robot for m in iter_decoded(run_log, "strata/r0/sim/pose")]
    assert len(x) == len(poses) == RUN_TICKS
    assert np.array_equal(x, [p.x for p in poses]) and np.array_equal(y, [p.y for p in poses])
    assert (np.abs(x) < hx).all() and (np.abs(y) < hy).all()
    # the view holds the whole field, and the path's own extent is inside it
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 < -hx and x1 > hx and y0 < -hy and y1 > hy
    assert x0 < x.min() and x.max() < x1 and y0 < y.min() and y.max() < y1


def test_wheel_and_vision_plots_hold_the_logged_values(run_log: Path) -> None:
    data = load_log(run_log)
    figs = make_figures(data)
    left = figs["wheels"].axes[0]
    applied = _line(left, "applied (wheels/state)")
    torques = [m.message.left.torque_nm for m in iter_decoded(run_log, "strata/r0/wheels/state")]
    assert np.array_equal(applied.get_ydata(), torques)
    assert left.get_ylabel() == "left wheel torque [N m]"
    # the scatter of the wide goal holds exactly the ticks the goal was seen
    goals = [m.message for m in iter_decoded(run_log, "strata/r0/vision/goal")]
    seen = np.array([(g.goal_wide.u, g.goal_wide.v) for g in goals if g.goal_wide.visible]).reshape(
        -1, 2
    )
    wide = figs["vision_image"].axes[0]
    offsets = wide.collections[0].get_offsets()
    assert np.allclose(offsets, seen)
    assert wide.get_ylim() == (1.0, 0.0)  # v down, as in the image


def test_learner_plots_replay_the_events_and_show_each_layer(tmp_path: Path) -> None:
    log = tmp_path / "learner.mcap"
    write_learner_log(log)
    files = plot_log(log, tmp_path / "png")
    # no wheels and no vision in this log: those plots are left out, not drawn empty
    assert [f.name for f in files] == ["log_path.png", "log_activations.png", "log_goals.png"]
    data = load_log(log)
    assert bottom_goals(data.msgs["learner/events"]) == FINAL_BOTTOM_GOALS
    figs = make_figures(data)
    planes = {ax.get_title().split()[0]: ax for ax in figs["goals"].axes}
    labels = {
        cam: {t.get_text(): t.get_position() for t in planes[cam].texts} for cam in messages.CAMERAS
    }
    assert labels["wide"] == {"0": (0.5, 0.5), "2": (1.0, 1.0)}
    assert labels["omni"] == {"3": (0.5, 0.5), "4": (1.0, 1.0)}
    act_axes = [ax for ax in figs["activations"].axes if ax.get_ylabel().startswith("layer")]
    assert len(act_axes) == len(LAYER_SIZES)
    for ax, n in zip(act_axes, LAYER_SIZES, strict=True):
        modules = [ln for ln in ax.get_lines() if ln.get_label().isdigit()]
        assert len(modules) == n
        # active-module bars: one colour segment set per module that was ever active
        assert len(ax.collections) == n


def test_state_index_to_image_plane() -> None:
    assert state_to_image(0) == ("wide", 0.0, 0.0)
    assert state_to_image(8) == ("wide", 1.0, 0.0)
    assert state_to_image(9) == ("wide", 0.0, 0.125)
    assert state_to_image(80) == ("wide", 1.0, 1.0)
    assert state_to_image(81) == ("omni", 0.0, 0.0)
    assert state_to_image(121) == ("omni", 0.5, 0.5)
    assert state_to_image(161) == ("omni", 1.0, 1.0)
    with pytest.raises(LogFormatError):
        state_to_image(162)


def test_state_places_follow_the_runs_omni_grid() -> None:
    """A polar or range-product omni grid puts its states where its nodes are, not on
    the square grid's places (the goals figure of such a run)."""
    from controller.learning import LearningConfig

    b = LearningConfig().bottom
    square = b.positions()
    assert [state_to_image(i, positions=square) for i in (0, 81, 121)] == [
        state_to_image(i) for i in (0, 81, 121)
    ]
    b.omni_grid = "polar"  # 16 sectors, sector 0 straight ahead (up in the image)
    polar = b.positions()
    cam, u, v = state_to_image(81 + 8 * 16, positions=polar)  # ring 8 (0.47), straight ahead
    assert cam == "omni" and u == pytest.approx(0.5) and v == pytest.approx(0.03)
    cam, u, v = state_to_image(81 + 8 * 16 + 4, positions=polar)  # a quarter turn left
    assert u == pytest.approx(0.03) and v == pytest.approx(0.5)
    b.omni_grid = "square"
    b.omni_range, b.omni_range_product = 3, True
    prod = b.positions()
    assert len(prod) == 81 + 243
    # the three range cells of omni node 4 (top row, middle) share its place
    assert {state_to_image(81 + 12 + r, positions=prod) for r in range(3)} == {("omni", 0.5, 0.0)}
    b.omni_range_product = False  # a range block's nodes have no place in an image
    with pytest.raises(LogFormatError):
        state_to_image(162, positions=b.positions())


def test_missing_world_file_falls_back_to_the_paths_extent(tmp_path: Path) -> None:
    log = tmp_path / "learner.mcap"
    write_learner_log(log, world=str(tmp_path / "gone.toml"))
    data = load_log(log)
    assert field_geometry(data.config) is None
    ax = make_figures(data)["path"].axes[0]
    assert "field walls" not in [ln.get_label() for ln in ax.get_lines()]
    x0, x1 = ax.get_xlim()
    # the scripted robot runs x -3.0 .. -0.01 and the ball sits at x 1.0: the view holds
    # them with a margin, and is much narrower than the 9 m field would be
    assert x0 < -3.0 and x1 > 1.0 and x1 - x0 < 6.0, (x0, x1)


def test_bad_logs_give_clear_errors(run_log: Path, tmp_path: Path) -> None:
    with pytest.raises(LogFileError):
        plot_log(tmp_path / "nope.mcap", tmp_path / "out")
    foreign = tmp_path / "foreign.mcap"
    with foreign.open("wb") as f:
        w = Writer(f)
        w.start()
        ch = w.register_channel("/chatter", "json", 0)
        w.add_message(ch, 1, b"{}", 1)
        w.finish()
    with pytest.raises(LogFormatError, match="not a Strata log"):
        plot_log(foreign, tmp_path / "out")
    short = tmp_path / "killed.mcap"
    short.write_bytes(run_log.read_bytes()[: run_log.stat().st_size // 3])
    with pytest.raises(LogTruncatedError, match="recover"):
        plot_log(short, tmp_path / "out")
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "controller",
            "log",
            "plot",
            str(short),
            "-o",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        env=peer_env(),
        cwd=PACKAGE_ROOT,
        timeout=60,
    )
    assert res.returncode == 1
    assert "error:" in res.stderr and "recover" in res.stderr and "Traceback" not in res.stderr


def test_cli_plot_prints_the_files(run_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "cli"
    res = subprocess.run(
        [sys.executable, "-m", "controller", "log", "plot", str(run_log), "-o", str(out)],
        capture_output=True,
        text=True,
        env=peer_env(),
        cwd=PACKAGE_ROOT,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == [str(out / n) for n in RUN_PNGS]


def _event(kind: str, layer: int, module: int = -1, state: int = -1, **detail: object) -> Any:
    return messages.LearnerEvent(
        tick=0, kind=kind, layer=layer, module=module, state=state, detail_json=json.dumps(detail)
    )


def test_a_loaded_hierarchy_sets_the_goals_and_later_events_apply_on_top() -> None:
    loaded = _event("hierarchy_loaded", 0, path="h.npz", ids=[0, 3, 7], goals=[40, 81, 161])
    upper = _event("hierarchy_loaded", 1, path="h.npz", ids=[0], goals=[2])
    events = [loaded, upper, _event("move", 0, 3, 121), _event("delete", 0, 7)]
    assert bottom_goals(events) == {0: 40, 3: 121}
    assert loaded_from(events) == "h.npz"
    assert loaded_from([_event("add", 0, 0, 40)]) is None


def test_camera_frames_are_the_logged_images_of_the_asked_ticks(run_log: Path) -> None:
    data = load_log(run_log)
    ticks = goal_ticks(data)
    assert ticks  # this run sees the goal in a camera at least
    for cam, tick in ticks.items():
        m = next(v for v in data.msgs["vision/goal"] if v.tick == tick)
        assert getattr(m, f"goal_{cam}").visible
    frames = camera_frames(run_log, data.robot, messages.CAMERAS, ticks)
    logged = {
        (m.topic.split("/")[3], m.sequence): messages.image_array(m.message)
        for m in iter_decoded(run_log)
        if m.topic.endswith("/image")
    }
    assert set(frames) == set(messages.CAMERAS)
    for cam, (tick, img) in frames.items():
        # the asked tick, or the last frame for a camera that never saw the goal
        assert tick == ticks.get(cam, RUN_TICKS - 1)
        assert np.array_equal(img, logged[(cam, tick)])
    # no ticks asked: the last frame of each camera
    last = camera_frames(run_log, data.robot)
    assert {c: t for c, (t, _) in last.items()} == dict.fromkeys(messages.CAMERAS, RUN_TICKS - 1)


def test_goals_drawn_over_a_frame_from_a_loaded_hierarchy_or_said_missing(
    run_log: Path, tmp_path: Path
) -> None:
    from controller.mcaplog.plot_figures import fig_goals

    log = tmp_path / "learner.mcap"
    write_learner_log(log)
    data = load_log(log)
    data.frames = camera_frames(run_log, data.robot)
    data.msgs["learner/events"] = [
        _event("hierarchy_loaded", 0, path="runs/h.npz", ids=[4, 9], goals=[40, 121])
    ]
    fig = fig_goals(data)
    assert "2 modules, loaded from runs/h.npz" in fig.get_suptitle()
    wide, omni = fig.axes[:2]
    assert [t.get_text() for t in wide.texts] == ["4"] and [t.get_text() for t in omni.texts] == [
        "9"
    ]
    for ax in (wide, omni):
        assert len(ax.get_images()) == 1
        assert ax.get_images()[0].get_extent() == [0, 1, 1, 0]
        assert f"(tick {RUN_TICKS - 1})" in ax.get_title()
    # a log without the goals says where they are instead of drawing an empty figure
    data.msgs["learner/events"] = [_event("layer_built", 1)]
    fig = fig_goals(data)
    assert "0 modules" in fig.get_suptitle()
    assert any("hierarchy_loaded" in t.get_text() for t in fig.texts)


def test_path_legend_is_outside_the_field(run_log: Path) -> None:
    fig = make_figures(load_log(run_log))["path"]
    ax = fig.axes[0]
    assert ax.get_legend() is None and len(fig.legends) == 1
    fig.draw_without_rendering()  # runs the layout (a bare Figure's canvas draws nothing)
    # beside the axes: it covers neither the start nor the path
    right_edge = ax.transData.transform((ax.get_xlim()[1], 0.0))[0]  # the drawn box's
    assert fig.legends[0].get_window_extent().x0 >= right_edge
