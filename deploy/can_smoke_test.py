#!/usr/bin/env python3
"""CAN smoke test: find both ODrives, then spin each wheel gently, one at a time.

    python deploy/can_smoke_test.py [--config /etc/strata/robot.toml] [--torque 0.05]
                                   [--seconds 1.0] [--interface socketcan --channel can0]
                                   [--calibrate]
    python deploy/can_smoke_test.py --emulate      # the same against an emulated ODrive
    python deploy/can_smoke_test.py --emulate --calibrate \
        --emulate-calibration-failure PHASE_RESISTANCE_OUT_OF_RANGE

Lift the robot so that its wheels are off the ground. For each wheel it prints the
firmware (start-up refuses anything but 0.6.x), the heartbeat, the axis state, error and
procedure result, the bus voltage and current and the FET and motor temperatures. With
``--calibrate`` it first runs the ODrives' full calibration sequence (the motors beep
and turn) and prints each axis's procedure result (and disarm reason when it failed).
Then it applies ``--torque`` N m forward to each wheel alone for ``--seconds`` and
reports how far and how fast it turned (from the encoder estimates). It checks the
wheel turned *forward* (so ``can.direction`` is right) and the other one stayed still,
then zero torque, idle. Exit code 0 when everything passed.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controller.config import load_config  # noqa: E402
from hal.can import protocol as p  # noqa: E402
from hal.can.drive import WHEELS, CanWheelDrive  # noqa: E402
from hal.can.emulator import EmulatedODrive  # noqa: E402
from hal.errors import StrataError  # noqa: E402


def spin(drive: CanWheelDrive, wheel: int, torque: float, seconds: float) -> tuple[bool, str]:
    before = drive.state()
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:  # commands well inside the command timeout
        drive.apply(torque if wheel == 0 else 0.0, torque if wheel == 1 else 0.0)
        time.sleep(0.02)
    during = drive.state()
    drive.stop()
    time.sleep(0.5)  # let it coast to rest before the next wheel
    turned = [
        during.left.angle_rad - before.left.angle_rad,
        during.right.angle_rad - before.right.angle_rad,
    ]
    speed = (during.left, during.right)[wheel].velocity_rad_s
    other = turned[1 - wheel]
    ok = turned[wheel] > 0.2 and abs(other) < 0.5 * abs(turned[wheel])
    msg = (
        f"{WHEELS[wheel]:>5}: turned {turned[wheel]:+.2f} rad, {speed:+.1f} rad/s at the end "
        f"({speed * drive.can_config.wheel_radius_m:+.2f} m/s); other wheel {other:+.2f} rad"
    )
    if turned[wheel] <= 0.2:
        msg += (
            "  <- FAIL: turned backwards, flip its can.direction"
            if turned[wheel] < -0.2
            else "  <- FAIL: did not turn (torque too low, axis not calibrated, or wrong node id)"
        )
    elif not ok:
        msg += "  <- FAIL: the other wheel moved: node ids swapped?"
    return ok, msg


def _num(v: float | None, fmt: str, unit: str) -> str:
    return "not read" if v is None else f"{v:{fmt}} {unit}"


def report(drive: CanWheelDrive) -> None:
    """Firmware, heartbeat, state, error, procedure result, bus and temperatures."""
    # the telemetry comes at can.telemetry_period_s; wait for one round
    end = time.monotonic() + 2 * drive.can_config.telemetry_period_s + 0.5
    while time.monotonic() < end and any(
        r["bus_voltage_v"] is None or r["fet_temp_c"] is None for r in drive.axis_report()
    ):
        time.sleep(0.02)
    for r in drive.axis_report():
        print(
            f"  {r['wheel']}: {r['firmware']}, heartbeat {1e3 * r['heartbeat_age_s']:.0f} ms "
            f"ago, {r['axis_state']}, {r['axis_error']}, procedure result "
            f"{r['procedure_result']}\n"
            f"      bus {_num(r['bus_voltage_v'], '.2f', 'V')}, "
            f"{_num(r['bus_current_a'], '.2f', 'A')}; FET "
            f"{_num(r['fet_temp_c'], '.1f', 'deg C')}, motor "
            f"{_num(r['motor_temp_c'], '.1f', 'deg C')}"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Spin each wheel gently over CAN.")
    ap.add_argument("--config", help="a Strata TOML file (its [can] and [hal.drive] tables)")
    ap.add_argument("--interface", help="python-can interface (default from config)")
    ap.add_argument("--channel", help="CAN channel (default from config)")
    ap.add_argument("--torque", type=float, default=0.05, help="wheel torque, N m (default 0.05)")
    ap.add_argument("--seconds", type=float, default=1.0, help="per wheel (default 1)")
    ap.add_argument("--emulate", action="store_true", help="run an emulated ODrive (virtual bus)")
    ap.add_argument("--calibrate", action="store_true", help="run the full calibration first")
    ap.add_argument(
        "--emulate-calibration-failure",
        metavar="RESULT",
        choices=[r.name for r in p.ProcedureResult if r.name != "SUCCESS"],
        help="with --emulate: the left axis's calibration ends with this procedure result",
    )
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        cfg = load_config(args.config)
        if args.emulate:
            cfg.can.update(interface="virtual", channel=args.channel or "strata-smoke")
        if args.interface:
            cfg.can.interface = args.interface
        if args.channel:
            cfg.can.channel = args.channel
        cc, dc = cfg.can, cfg.hal.drive
        if abs(args.torque) > dc.torque_limit_nm:
            raise StrataError(f"--torque {args.torque} is above the limit {dc.torque_limit_nm} N m")
        emu = EmulatedODrive(cc.channel, cc.node_ids, heartbeat_period_s=cc.heartbeat_period_s)
        if args.emulate:
            emu.start()
            if args.emulate_calibration_failure:
                emu.fail_calibration(
                    cc.node_ids[0], p.ProcedureResult[args.emulate_calibration_failure]
                )
        try:
            with CanWheelDrive(cc, dc) as drive:
                print(f"CAN {cc.interface}/{cc.channel}: both ODrives answer")
                report(drive)
                calibrated = True
                if args.calibrate:
                    drive.stop()
                    print("calibrating (full calibration sequence) ...")
                    for w, res in zip(WHEELS, drive.calibrate(), strict=True):
                        print(f"  {w:>5}: procedure result {res}")
                        calibrated &= res == "SUCCESS"
                    if not calibrated:
                        drive.rearm()  # clear CALIBRATION_ERROR; the spin shows what is left
                results = [spin(drive, w, args.torque, args.seconds) for w in (0, 1)]
                for _, msg in results:
                    print(msg)
                st = drive.state()
                print(
                    f"health {st.health.value}{' (' + st.fault + ')' if st.fault else ''}, "
                    f"bus {st.bus}, garbage frames {st.stats['rx_garbage']}, "
                    f"dropped {st.stats['tx_dropped']}"
                )
                ok = calibrated and all(r[0] for r in results) and st.health.value == "ready"
        finally:
            if args.emulate:
                emu.stop()
    except StrataError as exc:
        print(f"can smoke test: {exc}", file=sys.stderr)
        return 2
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
