"""The CAN drive's service calls over the bus: per-axis report, Set_Limits, SDO
endpoint reads and writes, calibration, Get_Error, and the ODrive's own watchdog set
through SDO from the firmware's ``flat_endpoints.json`` (:func:`load_endpoints`).
Public methods of :class:`hal.can.drive.CanWheelDrive`, which derives from
:class:`AxisService`."""

from __future__ import annotations

import json
import logging
import time
from typing import Any

from hal.can import protocol as p
from hal.can.axis import PAIR_FIELDS, WHEELS
from hal.can.link import IDLE_FEED_S, CanLink
from hal.errors import ConfigError, DriveError, DriveTimeoutError

log = logging.getLogger("hal.can.drive")


class AxisService(CanLink):
    """Service calls to the two axes (see the module docstring)."""

    def axis_report(self) -> list[dict[str, Any]]:
        """Per wheel: node id, heartbeat age s, firmware, axis state, decoded error, the
        heartbeat's procedure result and trajectory-done flag, the last Get_Error's
        active errors and disarm reason, and the telemetry (motor side, None until read)."""
        now = time.monotonic()
        return [
            {
                "wheel": self._name(i),
                "node_id": n.node_id,
                "heartbeat_age_s": None if n.hb_time is None else now - n.hb_time,
                "firmware": None if n.version is None else str(n.version),
                "serial_number": n.serial_number,
                "axis_state": p.describe_state(n.axis_state),
                "axis_error": p.describe_error(n.axis_error),
                "procedure_result": p.describe_result(n.procedure_result),
                "trajectory_done": n.trajectory_done,
                "active_errors": None if n.err_time is None else p.describe_error(n.active_errors),
                "disarm_reason": None if n.err_time is None else p.describe_error(n.disarm_reason),
                **{f: getattr(n, f) for pair in PAIR_FIELDS.values() for f in pair},
            }
            for i, n in enumerate(self._nodes)
        ]

    def set_limits(self, velocity_limit_rev_s: float, current_limit_a: float) -> None:
        """Set_Limits to both axes: velocity limit (motor rev/s) and current limit (A)."""
        self._send_all(lambda n: p.encode_set_limits(n, velocity_limit_rev_s, current_limit_a))

    def sdo_write(self, wheel: int, endpoint_id: int, kind: str, value: float | int | bool) -> None:
        """Write ``value`` of type ``kind`` (flat_endpoints.json's type) to an endpoint of
        wheel ``wheel`` (0 left, 1 right). The ODrive does not confirm; read it back."""
        node = self._nodes[wheel].node_id
        self._send_frame(p.encode_sdo_write(node, endpoint_id, kind, value))

    def sdo_read(self, wheel: int, endpoint_id: int, kind: str, timeout_s: float = 0.2) -> Any:
        """Read an endpoint of wheel ``wheel``; raises :class:`DriveTimeoutError` when
        the ODrive does not answer within ``timeout_s``."""
        node = self._nodes[wheel].node_id
        key = (node, endpoint_id)
        with self._sdo_cond:
            self._sdo_answers.pop(key, None)
        self._send_frame(p.encode_sdo_read(node, endpoint_id))
        with self._sdo_cond:
            if not self._sdo_cond.wait_for(lambda: key in self._sdo_answers, timeout_s):
                raise DriveTimeoutError(
                    f"{self._name(wheel)}: no answer to SDO read of endpoint {endpoint_id}"
                )
            raw = self._sdo_answers.pop(key)
        return p.sdo_value(kind, raw)

    def calibrate(self, timeout_s: float = 30.0) -> list[str]:
        """Run FULL_CALIBRATION_SEQUENCE on both axes (drive must be disengaged: call
        :meth:`stop` first) and wait until both are back in IDLE. Returns per wheel the
        procedure result (with the disarm reason when it failed)."""
        if self._engaged:
            raise DriveError("calibrate() needs idle axes; call stop() first")
        t0 = time.monotonic()
        self._send_all(lambda n: p.encode_set_axis_state(n, p.AxisState.FULL_CALIBRATION_SEQUENCE))
        hb = self.can_config.heartbeat_period_s
        # first a heartbeat that shows the sequence running (or already refused), then idle
        self._wait(
            lambda: all(n.hb_time and n.hb_time > t0 + hb for n in self._nodes), 3 * hb + 0.5, None
        )
        self._wait(
            lambda: all(
                n.axis_state == p.AxisState.IDLE and n.procedure_result != p.ProcedureResult.BUSY
                for n in self._nodes
            ),
            timeout_s,
            lambda: "calibration did not finish: " + self._axis_summary(),
        )
        self._read_errors(t0)
        out = []
        for i, n in enumerate(self._nodes):
            if n.procedure_result == p.ProcedureResult.SUCCESS:
                out.append("SUCCESS")
            else:
                out.append(
                    f"{p.describe_result(n.procedure_result)}, disarm reason {self._disarm(i)}"
                )
        return out

    def encoder_estimates(self) -> list[tuple[float, float]]:
        """The last encoder estimates per wheel as received: motor rev, motor rev/s."""
        return [(n.pos_rev, n.vel_rev_s) for n in self._nodes]

    def _name(self, i: int) -> str:
        return f"{WHEELS[i]} wheel (node {self._nodes[i].node_id})"

    def _axis_summary(self) -> str:
        return "; ".join(f"{self._name(i)}: {self._detail(i)}" for i in range(len(self._nodes)))

    def _disarm(self, i: int) -> str:
        n = self._nodes[i]
        return "not read" if n.err_time is None else p.describe_error(n.disarm_reason)

    def _detail(self, i: int, with_error: bool = True) -> str:
        """State, procedure result, disarm reason (and axis error) of axis ``i``."""
        n = self._nodes[i]
        out = (
            f"state {p.describe_state(n.axis_state)}, procedure result "
            f"{p.describe_result(n.procedure_result)}, disarm reason {self._disarm(i)}"
        )
        if n.axis_error and with_error:
            out += f", axis error {p.describe_error(n.axis_error)}"
        return out

    def _read_errors(self, since: float, timeout_s: float = 0.3) -> None:
        """Ask every axis for Get_Error and wait (up to ``timeout_s``) for answers
        newer than ``since``."""
        self._send_all(lambda n: p.encode_request(n, p.GET_ERROR))
        self._wait(
            lambda: all(n.err_time is not None and n.err_time > since for n in self._nodes),
            timeout_s,
            None,
        )

    def _set_odrive_watchdog(self) -> None:
        """The ODrive's own watchdog through SDO, so a hung robot computer stops the
        wheels even when this process cannot. Needs the firmware's flat_endpoints.json:
        endpoint ids differ between firmware versions and boards."""
        cc = self.can_config
        if not cc.flat_endpoints:
            log.warning(
                "CAN drive: the ODrives' own watchdog is not set (can.flat_endpoints not "
                "given); only this process stops the wheels on a command timeout"
            )
            return
        ids = load_endpoints(cc.flat_endpoints, [n.version for n in self._nodes])
        timeout_id, timeout_kind = ids["axis0.config.watchdog_timeout"]
        enable_id, enable_kind = ids["axis0.config.enable_watchdog"]
        enable = cc.odrive_watchdog_s > 0
        for i in range(len(self._nodes)):
            if enable:
                self.sdo_write(i, timeout_id, timeout_kind, cc.odrive_watchdog_s)
            self.sdo_write(i, enable_id, enable_kind, enable)
            got_on = self.sdo_read(i, enable_id, enable_kind)
            got_t = self.sdo_read(i, timeout_id, timeout_kind)
            if bool(got_on) != enable or (enable and abs(got_t - cc.odrive_watchdog_s) > 1e-6):
                raise DriveError(
                    f"{self._name(i)}: the ODrive's watchdog reads back enabled={got_on}, "
                    f"timeout {got_t} s after writing {enable}, {cc.odrive_watchdog_s} s"
                )
        if enable:
            self._idle_feed_s = min(IDLE_FEED_S, cc.odrive_watchdog_s / 4)
        log.info("CAN drive: ODrive watchdogs %s", f"{cc.odrive_watchdog_s} s" if enable else "off")


def load_endpoints(path: str, versions: list[p.Version | None]) -> dict[str, tuple[int, str]]:
    """Endpoint name -> (id, type) from ODrive's ``flat_endpoints.json`` at ``path``.

    The ids are specific to one firmware version (and board): the file's
    ``fw_version`` must be the firmware the axes reported, or writing an id could
    change some other setting.
    """
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
        fw = str(doc.get("fw_version", ""))
        endpoints = doc["endpoints"]
        out = {str(k): (int(v["id"]), str(v["type"])) for k, v in endpoints.items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ConfigError(f"can.flat_endpoints {path}: not a flat_endpoints.json ({exc})") from exc
    found = {".".join(map(str, v.fw)) for v in versions if v is not None}
    if found != {fw}:
        raise ConfigError(
            f"can.flat_endpoints {path} is for firmware {fw or '(none given)'}, the ODrives "
            f"run {', '.join(sorted(found))}: endpoint ids differ between versions"
        )
    for name in ("axis0.config.watchdog_timeout", "axis0.config.enable_watchdog"):
        if name not in out:
            raise ConfigError(f"can.flat_endpoints {path} has no endpoint {name}")
    return out
