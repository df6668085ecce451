"""The vision peer: pairs the two cameras' images of a tick
(:class:`~controller.vision.pairing.FramePairer`), finds the goal and the ball in each
(inside the omni mirror's disc on a robot: :mod:`controller.vision.circle`) and
publishes one ``vision/goal`` message per tick (sequence = tick)."""

from __future__ import annotations

import logging
import time
from typing import Any

from controller import messages
from controller.bus import BusOptions, Node
from controller.config import StrataConfig
from controller.peers.lockstep import OncePerTick
from controller.peers.ticktrace import TickTrace
from controller.vision.circle import mirror_circles
from controller.vision.pairing import FramePairer
from controller.vision.segment import BlobResult, Segmenter

log = logging.getLogger(__name__)


def _fill(dst: Any, b: BlobResult) -> None:
    dst.visible, dst.u, dst.v, dst.area_px = b.visible, b.u, b.v, b.area_px


def run(cfg: StrataConfig, bus: BusOptions) -> int:
    seg = Segmenter.from_config(cfg.vision)
    circles = mirror_circles(cfg)
    log.info("vision: mirror circles (cx, cy, r px) %s", circles or "none")
    node = Node("vision", cfg.robot.id, bus)
    node.install_signal_handlers()
    pairer = FramePairer(messages.CAMERAS, on_drop=node.drop)
    trace = TickTrace("vision")
    with node:
        pub = node.publisher("vision/goal")
        once = OncePerTick()

        def on_image(msg: Any, seq: int, stamp_ns: int) -> None:
            if msg.frame_id not in messages.CAMERAS:
                raise messages.MessageError("unknown_camera", f"frame_id {msg.frame_id!r}")
            trace.mark(seq, f"{msg.frame_id}.decoded")
            frames = pairer.add(msg.frame_id, seq, (msg, stamp_ns))
            if frames is None:
                return
            if (why := once.admit(seq)) is not None:  # this tick is done: one answer each
                node.drop("camera/*/image", why, f"seq {seq}")
                return
            t = time.perf_counter()
            out = messages.VisionGoal(tick=seq, stamp_ns=min(s for _, s in frames.values()))
            for cam in messages.CAMERAS:
                goal, ball = seg.find(messages.image_array(frames[cam][0]), circle=circles.get(cam))
                _fill(getattr(out, f"goal_{cam}"), goal)
                _fill(getattr(out, f"ball_{cam}"), ball)
            out.process_ms = (time.perf_counter() - t) * 1e3
            trace.mark(seq, "segmented")
            pub.put(out, seq=seq, stamp_ns=out.stamp_ns)
            trace.mark(seq, "put")

        # One subscription for both cameras: their images arrive in publication order
        # (two subscriptions run on two threads and can drift apart under load).
        node.subscribe("camera/*/image", on_image, trace=trace)
        node.announce()
        node.stop.wait()
        node.report.update(published=pub.count, pending_max=pairer.pending_max)
        trace.close()
        log.info("vision: %d ticks processed; drops %s", pub.count, node.drop_summary())
    return 0
