"""The live-view peer: :class:`controller.liveview.LiveView` (a Foxglove WebSocket
server) subscribed to every message on ``strata/**`` until SIGINT / SIGTERM."""

from __future__ import annotations

import logging
import threading
import time
from typing import TYPE_CHECKING, Any

from controller.bus import BusOptions, Node
from controller.liveview import DEFAULT_PORT, LiveView

if TYPE_CHECKING:
    from controller.config import StrataConfig

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_PORT", "QUIET_WARN_S", "run"]

#: say so when nothing has come from the bus for this long after start (s, wall)
QUIET_WARN_S = 10.0


def run(
    cfg: StrataConfig,
    bus: BusOptions,
    *,
    host: str = "127.0.0.1",
    port: int = DEFAULT_PORT,
    on_ready: Any = None,
    on_receiving: Any = None,
    robot_time: bool | None = None,
) -> int:
    """Serve the bus to Foxglove until SIGINT / SIGTERM. ``on_ready(url)`` is called
    once the server listens (``strata view`` prints it); ``on_receiving(seconds)`` once
    the first message arrives, or with ``None`` every :data:`QUIET_WARN_S` of silence
    before that (joining a bus takes a few seconds; a client that connects earlier sees
    the channels appear as they arrive). ``robot_time``: stamp in robot time (default:
    if the config's backend is the simulator)."""
    robot = cfg.robot.id
    view = LiveView(
        robot,
        host=host,
        port=port,
        robot_time=cfg.hal.backend == "sim" if robot_time is None else robot_time,
        period_ns=round(float(cfg.hal.period_s) * 1e9),
    )
    node = Node("view", robot, bus)
    if threading.current_thread() is threading.main_thread():
        node.install_signal_handlers()
    try:
        with node:
            node.subscribe_raw("strata/**", view.on_sample)
            node.announce()
            log.info("view: Foxglove WebSocket server on %s", view.url)
            if on_ready is not None:
                on_ready(view.url)
            t0 = time.monotonic()
            while not node.stop.is_set():
                if view.receiving.wait(min(QUIET_WARN_S, 0.2)):
                    if on_receiving is not None:
                        on_receiving(time.monotonic() - t0)
                    break
                if on_receiving is not None and time.monotonic() - t0 >= QUIET_WARN_S:
                    on_receiving(None)
                    t0 = time.monotonic()
            node.stop.wait()
            node.report.update(served=dict(view.served), refused=dict(view.refused))
    finally:
        view.stop()
    log.info("view: served %s; refused %s", dict(view.served), dict(view.refused))
    return 0
