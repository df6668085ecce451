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

#: at most this many ticks wait for their second camera's frame
_MAX_PENDING = 30
#: a tick whose first frame came this long ago (wall, s) is not getting its second
_PAIR_WAIT_S = 1.0


def _fill(dst: Any, b: BlobResult) -> None:
    dst.visible, dst.u, dst.v, dst.area_px = b.visible, b.u, b.v, b.area_px


def run(cfg: dict[str, Any], bus: BusOptions) -> int:
    seg = Segmenter.from_config(cfg["vision"])
    circles = (
        {"omni": tuple(cfg["vision"]["omni_circle"])} if cfg["vision"].get("omni_circle") else {}
    )
    node = Node("vision", cfg["robot"]["id"], bus)
    node.install_signal_handlers()
    pending: dict[int, dict[str, tuple[Any, int]]] = {}
    born: dict[int, float] = {}  # seq -> time.monotonic() of its first frame
    lock = threading.Lock()
    published = 0
    last_done: int | None = None  # sequence number of the newest paired tick
    pending_max = 0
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

        def give_up_unpaired() -> None:
            """Keep at most _MAX_PENDING incomplete ticks (call with ``lock`` held).

            The hal's two frames of a tick arrive right after each other, in tick order.
            So first a tick that has waited _PAIR_WAIT_S for its second frame is given
            up (this heals whatever a burst of bad frames left behind); then, while
            there are too many, the one farthest from the newest paired tick: a
            far-future or far-past sequence number is a replay or a hostile frame,
            never the hal's next tick. (Pruning everything older than the newest frame
            let one frame with a huge sequence number throw away the real tick waiting
            for its second half.) Before any tick paired: the oldest arrival.
            """
            nonlocal pending_max
            pending_max = max(pending_max, len(pending))
            now = time.monotonic()
            victims = [s for s, t in born.items() if now - t > _PAIR_WAIT_S]
            for s in victims:
                del pending[s], born[s]
                node._drop("camera/*/image", "unpaired", f"seq {s}: waited {_PAIR_WAIT_S} s")
            while len(pending) > _MAX_PENDING:
                if last_done is None:
                    victim = next(iter(pending))
                else:
                    victim = max(pending, key=lambda s: abs(s - last_done))
                del pending[victim], born[victim]
                node._drop("camera/*/image", "unpaired", f"seq {victim}")

        def on_image(msg: Any, seq: int, stamp_ns: int) -> None:
            nonlocal last_done
            cam = msg.frame_id
            if cam not in messages.CAMERAS:
                raise messages.MessageError("unknown_camera", f"frame_id {cam!r}")
            with lock:
                slot = pending.get(seq)
                if slot is None:
                    slot = pending[seq] = {}
                    born[seq] = time.monotonic()
                if cam in slot:
                    node._drop(f"camera/{cam}/image", "duplicate", f"seq {seq}")
                    return
                slot[cam] = (msg, stamp_ns)
                if len(slot) < len(messages.CAMERAS):
                    give_up_unpaired()
                    return
                frames = pending.pop(seq)
                del born[seq]
                last_done = seq
            process(seq, frames)

        # One subscription for both cameras: their images arrive in publication order
        # (two subscriptions run on two threads and can drift apart under load).
        node.subscribe("camera/*/image", on_image)
        node.announce()
        node.stop.wait()
        node.report.update(published=published, pending_max=pending_max)
        log.info("vision: %d ticks processed; drops %s", published, node.drop_summary())
    return 0
