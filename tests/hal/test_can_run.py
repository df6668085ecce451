"""`strata run --backend can --can-interface virtual`: learner-side commands travel as
CANSimple frames to the emulated ODrive, which turns the simulated robot's wheels and
reports their encoders back as wheel state; everything lands in the log."""

from __future__ import annotations

import math
from pathlib import Path

from controller.config import load_config
from controller.run import run_stack
from tests.controller.test_pipeline import read_log


def test_can_virtual_run_logs_commands_and_both_wheels(tmp_path: Path) -> None:
    cfg = load_config(seed=2)
    cfg.hal.backend = "can"
    cfg.can.update(interface="virtual", emulate=True, channel="strata-test-run")
    rec = tmp_path / "can.mcap"
    res = run_stack(cfg, seconds=4.0, record=rec, progress=False)
    assert res.ok, res.exit_codes
    log = read_log(rec)
    n = round(4.0 / cfg.hal.period_s)
    assert len(log["wheels/command"]) == n and len(log["wheels/state"]) == n
    states = [m for _, m in log["wheels/state"]]
    assert all(s.health == "ready" and s.bus == "ok" for s in states)
    # torque reached both wheels (through the CAN frames), and they turned
    for side in ("left", "right"):
        assert max(abs(getattr(s, side).torque_nm) for s in states) > 0.05, side
        angle = [getattr(s, side).angle_rad for s in states]
        assert max(angle) - min(angle) > 0.1, side
    # the ODrives' telemetry (asked for every 0.5 s) is in the logged wheel state
    last = states[-1]
    assert (last.left.bus_voltage_v, last.right.fet_temp_c, last.right.motor_temp_c) == (
        24.0,
        31.5,
        28.0,
    )
    poses = [(m.robot.x, m.robot.y) for _, m in log["sim/pose"]]
    assert sum(math.dist(a, b) for a, b in zip(poses, poses[1:], strict=False)) > 0.1
    # hardware (the CAN path) logs in wall time, and says so
    from controller.mcaplog.info import describe
    from controller.mcaplog.reader import wall_times

    info = describe(rec)
    assert info.time_base == "wall" and info.start_ns is not None and info.start_ns > 1.7e18
    assert wall_times(rec) == {}
    # ... and `strata log plot` draws it: bus voltage and both temperatures, per wheel
    from controller.mcaplog.plot import load_log, make_figures, plot_log

    figs = make_figures(load_log(rec))
    axes = figs["drive"].axes
    assert [len(ax.lines) for ax in axes] == [2, 2, 2, 2]  # left and right on every row
    volts = axes[0].lines[0].get_ydata()
    assert len(volts) >= 4 and set(volts) == {24.0}  # 4 s at one reading every 0.5 s
    assert any(p.name == "log_drive.png" for p in plot_log(rec, tmp_path / "plots"))
