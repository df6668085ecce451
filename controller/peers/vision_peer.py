"""The vision peer: pairs the two cameras' images of a tick, finds the goal and the
ball in each, publishes one ``vision/goal`` message per tick (sequence = tick)."""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from controller import messages
from controller.bus import BusOptions, Node
from controller.vision.segment import BlobResult, Segmenter

log = logging.getLogger(__name__)

#: frames of an incomplete tick older than this many ticks are given up
_MAX_PENDING = 30


def _fill(dst: Any, b: BlobResult) -> None:
    dst.visible, dst.u, dst.v, dst.area_px = b.visible, b.u, b.v, b.area_px


def run(cfg: dict[str, Any], bus: BusOptions) -> int:
    seg = Segmenter.from_config(cfg["vision"])
    circles = {"omni": tuple(cfg["vision"]["omni_circle"])} if cfg["vision"].get("omni_circle") else {}
    node = Node("vision", cfg["robot"]["id"], bus)
    node.install_signal_handlers()
    pending: dict[int, dict[str, tuple[Any, int]]] = {}
    lock = threading.Lock()
    published = 0
    with node:
        pub = node.publisher("vision/goal")

        def process(tick: int, frames: dict[str, tuple[Any, int]]) -> None:
            nonlocal published
            t = time.perf_counter()
            out = messages.VisionGoal(tick=tick, stamp_ns=min(s for _, s in frames.values()))
            for cam in messages.CAMERAS:
                goal, ball = seg.find(messages.image_array(frames[cam][0]), circle=circles.get(cam))
                _fill(getattr(out, f"goal_{cam}"), goal)
                _fill(getattr(out, f"ball_{cam}"), ball)
            out.process_ms = (time.perf_counter() - t) * 1e3
            pub.put(out, seq=tick, stamp_ns=out.stamp_ns)
            published += 1

        def on_image(cam: str):
            def handler(msg: Any, seq: int, stamp_ns: int) -> None:
                with lock:
                    slot = pending.setdefault(seq, {})
                    if cam in slot:
                        node._drop(f"camera/{cam}/image", "duplicate", f"seq {seq}")
                        return
                    slot[cam] = (msg, stamp_ns)
                    if len(slot) < len(messages.CAMERAS):
                        for old in [s for s in pending if s < seq - _MAX_PENDING]:
                            del pending[old]
                            node._drop("camera/*/image", "unpaired", f"seq {old}")
                        return
                    frames = pending.pop(seq)
                process(seq, frames)
            return handler

        for cam in messages.CAMERAS:
            node.subscribe(f"camera/{cam}/image", on_image(cam))
        node.announce()
        node.stop.wait()
        node.report["published"] = published
        log.info("vision: %d ticks processed; drops %s", published, node.drop_summary())
    return 0
