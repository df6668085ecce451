"""deploy/can_smoke_test.py against the emulated ODrive: what it prints about the ODrives
(firmware, bus, temperatures) and a failed calibration's procedure result."""

from __future__ import annotations

import importlib.util
from pathlib import Path

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


def _smoke_main():
    spec = importlib.util.spec_from_file_location("can_smoke_test", DEPLOY / "can_smoke_test.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.main


def test_smoke_test_prints_firmware_bus_temperatures_and_a_failed_calibration(capsys):
    rc = _smoke_main()(
        [
            "--emulate",
            "--channel",
            "smoke-calibration",
            "--seconds",
            "0.3",
            "--calibrate",
            "--emulate-calibration-failure",
            "PHASE_RESISTANCE_OUT_OF_RANGE",
        ]
    )
    out = capsys.readouterr().out
    assert rc == 1, out  # a failed calibration fails the smoke test
    assert "left wheel (node 0): firmware 0.6.10 (hardware 4.4.58)" in out
    assert "bus 24.00 V, 0.10 A; FET 31.5 deg C, motor 28.0 deg C" in out
    assert (
        "left: procedure result PHASE_RESISTANCE_OUT_OF_RANGE, disarm reason "
        "CALIBRATION_ERROR (0x40000000)" in out
    )
    assert "right: procedure result SUCCESS" in out
    assert out.strip().endswith("FAIL")
