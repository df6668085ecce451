"""The live-view peer: :class:`controller.liveview.LiveView` (a Foxglove WebSocket
server) subscribed to every message on ``strata/**`` until SIGINT / SIGTERM."""

from __future__ import annotations

import logging
import threading
from typing import TYPE_CHECKING, Any

from controller.bus import BusOptions, Node
from controller.liveview import DEFAULT_PORT, LiveView

if TYPE_CHECKING:
    from controller.config import StrataConfig

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_PORT", "run"]


def run(
    cfg: StrataConfig,
    bus: BusOptions,
    *,
    host: str = "127.0.0.1",
    port: int = DEFAULT_PORT,
    on_ready: Any = None,
    robot_time: bool | None = None,
) -> int:
    """Serve the bus to Foxglove until SIGINT / SIGTERM. ``on_ready(url)`` is called
    once the server listens (``strata view`` prints it). ``robot_time``: stamp in robot
    time (default: if the config's backend is the simulator)."""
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
            node.stop.wait()
            node.report.update(served=dict(view.served), refused=dict(view.refused))
    finally:
        view.stop()
    log.info("view: served %s; refused %s", dict(view.served), dict(view.refused))
    return 0
