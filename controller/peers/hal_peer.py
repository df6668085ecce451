"""The hardware peer: publishes the cameras, wheel state (and the simulator's ground
truth) every control period, applies the wheel commands it receives.

In lockstep (the simulator) tick k goes: read both cameras and publish them with
sequence number k, publish wheel state, pose and clock, wait until the command
answering tick k arrives (or ``lockstep_timeout_s``: then the drive's own command
timeout has stopped the wheels), apply it, advance the world one period
(:mod:`controller.peers.lockstep`). So a run is the same however fast the peers are.
On a real robot the loop runs on the wall clock and commands are applied the moment
they arrive, if :class:`~controller.peers.lockstep.WallClockGate` admits them.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from typing import Any

from controller.bus import BusOptions, Node
from controller.config import StrataConfig
from controller.peers.hal_io import GuardedDrive, PlaceQueue, TickPublisher, run_ticks
from controller.peers.lockstep import LockstepGate, WallClockGate
from controller.peers.speculation import Speculator, can_speculate
from controller.peers.ticktrace import TickTrace
from hal.registry import open_hardware

log = logging.getLogger(__name__)


def run(
    cfg: StrataConfig,
    bus: BusOptions,
    *,
    ticks: int | None = None,
    wait_for: list[str] | None = None,
) -> int:
    hal_cfg = cfg.hal
    hw = open_hardware(hal_cfg.backend, cfg, cfg.seed)
    node = Node("hal", cfg.robot.id, bus)
    node.install_signal_handlers()
    slot = LockstepGate()
    trace = TickTrace("hal")
    with node, hw:
        assert hw.drive is not None
        drive = GuardedDrive(node, hw.drive)
        speculate = bool(hal_cfg.speculate) and can_speculate(hw)
        # a speculating hal steps and renders right after publishing: its puts go on
        # in a thread of their own meanwhile
        out = TickPublisher(node, hw, drive.limit, trace, threaded=speculate)
        places = PlaceQueue(hw)
        gate = WallClockGate(math.ceil(hw.drive.config.command_timeout_s / hw.period_s))

        def on_command(cmd: Any, seq: int, stamp_ns: int) -> None:
            if hw.lockstep:
                trace.mark(int(cmd.tick), "offer")
                verdict = slot.offer(int(cmd.tick), cmd)
                if verdict is not None:
                    node.drop("wheels/command", *verdict)
            elif (reason := gate.admit(int(cmd.tick), hw.tick)) is None:
                drive.apply(cmd)
            else:
                node.drop("wheels/command", reason, f"tick {cmd.tick} at tick {hw.tick}")

        # A command older than the drive's timeout is one its watchdog already stopped.
        # In lockstep the world waits for the command (its watchdog runs on sim time)
        # as long as lockstep_timeout_s: a command as old as that answers the tick still
        # open (the gate takes no other), so a peer starved on a loaded machine does not
        # make the run differ; a replay from an earlier run is older still.
        max_age_s = float(hw.drive.config.command_timeout_s)
        if hw.lockstep:
            max_age_s = max(max_age_s, float(hal_cfg.lockstep_timeout_s))
        node.subscribe("wheels/command", on_command, max_age_s=max_age_s, trace=trace)
        if bus.config_file and not node.keys.verifies("wheels/command"):
            log.warning(
                "hal: a secured bus (%s) but no key file (STRATA_KEY_FILE): wheel commands "
                "are not signature-checked, so a peer that relays them moves the wheels",
                bus.config_file,
            )
        node.queryable("wheels/rearm", drive.on_rearm)
        node.queryable("wheels/stop", lambda q: drive.on_stop(q, hw.tick))
        node.queryable("sim/place", places.on_query)
        node.announce()
        if wait_for:
            missing = node.wait_for_peers(wait_for, hal_cfg.ready_timeout_s)
            if node.stop.is_set():
                return 130
            if missing:
                why = f"did not come up within {hal_cfg.ready_timeout_s:.0f} s; not starting"
                log.error("hal: peers %s %s", sorted(missing), why)
                return 2
            time.sleep(0.2)  # let their subscriptions reach this session too
        n = ticks if ticks is not None else "unlimited"
        mode = "lockstep" if hw.lockstep else "wall clock"
        log.info("hal: running %s ticks of %.1f ms (%s)", n, hw.period_s * 1e3, mode)
        spec = Speculator(hw, drive, trace=trace) if speculate else None
        if spec is not None:
            # PyBullet holds the GIL while it steps and renders: the put thread, and a
            # command that refutes a guess, get in within 0.5 ms, not the default 5 ms
            sys.setswitchinterval(0.0005)
        t0 = time.monotonic()
        try:
            applied, waits_timed_out = run_ticks(
                hw,
                drive,
                slot,
                out,
                places,
                ticks,
                float(hal_cfg.lockstep_timeout_s),
                node.stop,
                spec,
            )
        finally:
            out.close()
            if spec is not None:
                spec.close()
        elapsed = time.monotonic() - t0
        if spec is not None:
            node.report["speculation"] = {
                "hits": spec.hits,
                "misses": spec.misses,
                "aborted": spec.aborted,
                "replayed": spec.replayed,
            }
        hw.drive.stop()
        node.report.update(
            ticks=hw.tick,
            ticks_without_command=waits_timed_out,
            commands_applied=applied,
            wall_s=round(elapsed, 3),
            drive=hw.drive.stats,
        )
        trace.close()
        rate = hw.tick / max(elapsed, 1e-9)
        log.info(
            "hal: %d ticks in %.1f s (%.1f ticks/s); %d ticks without a command; drops %s",
            hw.tick,
            elapsed,
            rate,
            waits_timed_out,
            node.drop_summary(),
        )
    return 0
