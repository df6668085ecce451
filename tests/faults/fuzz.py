"""Hostile and malformed payloads for every subscriber of a running stack.

A :class:`Fuzzer` puts on a live Zenoh session (the probe's): for each target it
draws a category at random (seeded) and builds one payload of it. Targets and the
key expressions they are put on:

- ``hal``: ``strata/<robot>/wheels/command``
- ``vision``: ``strata/<robot>/camera/{wide,omni}/image``
- ``explorer``: ``strata/<robot>/vision/goal``
- ``recorder``: what only the recorder's ``strata/**`` hears: another robot's wheel
  commands (huge torques) and keys under ours that are no Strata topic

(the recorder hears everything else too). Ticks are taken from ``current_tick`` (the
probe's clock) so that "stale", "current" and "future" mean what they say.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from controller import messages

U64 = 2**64 - 1

#: categories per target; each maps to a builder below
CATEGORIES: dict[str, tuple[str, ...]] = {
    "hal": (
        "random",
        "truncated",
        "wrong_schema",
        "non_finite",
        "huge",
        "stale",
        "future",
        "duplicate",
        "seq_mismatch",
        "no_envelope",
        "bad_envelope",
    ),
    "vision": (
        "random",
        "truncated",
        "wrong_schema",
        "bad_image",
        "stale",
        "future",
        "duplicate",
        "no_envelope",
        "bad_envelope",
    ),
    "explorer": (
        "random",
        "truncated",
        "wrong_schema",
        "non_finite",
        "out_of_range",
        "stale",
        "future",
        "duplicate",
        "no_envelope",
        "bad_envelope",
    ),
    "recorder": ("other_robot", "foreign_key", "foreign_no_envelope"),
}

Put = tuple[str, bytes, bytes | None]  # key expression, payload, attachment


#: commands come typed from every Strata publisher (untyped ones the hal drops first)
CMD_TAG = messages.type_tag(messages.WheelCommand)


class Fuzzer:
    """Builds and puts hostile payloads; :attr:`sent` counts (target, category)."""

    def __init__(
        self,
        session: zenoh.Session,
        robot: str,
        current_tick: Callable[[], int],
        seed: int,
        other_robot: str = "r-other",
    ) -> None:
        self.session = session
        self.robot = robot
        self.other = other_robot
        self.tick = current_tick
        self.rng = np.random.default_rng(seed)
        self.sent: Counter[tuple[str, str]] = Counter()
        self._pubs: dict[str, Any] = {}
        self.max_huge = 0.0

    # -- putting ----------------------------------------------------------------------
    def _pub(self, key: str) -> Any:
        pub = self._pubs.get(key)
        if pub is None:
            # reliable and blocking: every payload must arrive, or the counts mean nothing
            pub = self.session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
            )
            self._pubs[key] = pub
        return pub

    def put_one(self, target: str) -> int:
        """Build one payload for ``target`` (random category) and put it (one or more
        puts: a duplicate is sent twice). Returns the number of puts."""
        cats = CATEGORIES[target]
        cat = cats[int(self.rng.integers(len(cats)))]
        puts = getattr(self, f"_{target}")(cat)
        for key, payload, att in puts:
            if att is None:
                self._pub(key).put(payload)
            else:
                self._pub(key).put(payload, attachment=att)
        self.sent[(target, cat)] += len(puts)
        return len(puts)

    def close(self) -> None:
        for pub in self._pubs.values():
            pub.undeclare()
        self._pubs.clear()

    # -- pieces -------------------------------------------------------------------------
    def _env(self, seq: int, tag: bytes = b"") -> bytes:
        return messages.pack_envelope(seq, time.time_ns(), tag)

    def _bad_env(self) -> bytes:
        n = int(
            self.rng.choice(
                [
                    n
                    for n in range(1, 40)
                    if n not in (messages.ENVELOPE_SIZE, messages.TYPED_SIZE, messages.SIGNED_SIZE)
                ]
            )
        )
        return self.rng.bytes(n)

    def _random(self) -> bytes:
        return self.rng.bytes(int(self.rng.integers(1, 96)))

    def _truncate(self, data: bytes) -> bytes:
        return data[: int(self.rng.integers(1, len(data)))]

    def _stale_tick(self) -> int:
        now = self.tick()
        return max(0, now - int(self.rng.integers(2, 1000)))

    def _future_tick(self) -> int:
        return min(U64, self.tick() + 10 ** int(self.rng.integers(4, 20)))

    def _command(self, tick: int, left: float = 0.1, right: float = -0.1) -> bytes:
        return messages.WheelCommand(
            tick=tick, stamp_ns=time.time_ns(), left=left, right=right, source="fuzz"
        ).SerializeToString()

    def _wheel_state(self) -> bytes:
        m = messages.WheelStateMsg(tick=self.tick(), health="ready")
        m.left.angle_rad, m.right.velocity_rad_s = 1.5, -2.0
        return m.SerializeToString()

    def _clock(self) -> bytes:
        return messages.Clock(
            tick=self.tick(),
            sim_time_ns=123,
            period_ns=33_333_333,
            stamp_ns=time.time_ns(),
            lockstep=True,
        ).SerializeToString()

    def _image(self, camera: str, h: int = 8, w: int = 8, **over: Any) -> bytes:
        img = self.rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
        m = messages.image_message(img, time.time_ns(), camera)
        for k, v in over.items():
            setattr(m, k, v)
        return m.SerializeToString()

    def _goal(self, tick: int, u: float = 0.5) -> bytes:
        m = messages.VisionGoal(tick=tick, stamp_ns=time.time_ns())
        m.goal_wide.visible, m.goal_wide.u, m.goal_wide.v, m.goal_wide.area_px = True, u, 0.5, 4.0
        return m.SerializeToString()

    # -- per target ---------------------------------------------------------------------
    def _hal(self, cat: str) -> list[Put]:
        key = messages.key(self.robot, "wheels/command")
        now = self.tick()
        env = self._env(now, CMD_TAG)
        if cat == "random":
            return [(key, self._random(), env)]
        if cat == "truncated":
            return [(key, self._truncate(self._command(now, 0.3, 0.4)), env)]
        if cat == "wrong_schema":
            return [(key, self._wheel_state(), env)]
        if cat == "non_finite":
            bad = [float("nan"), float("inf"), float("-inf")]
            left = bad[int(self.rng.integers(3))]
            return [(key, self._command(now, left, 0.2 if self.rng.random() < 0.5 else left), env)]
        if cat == "huge":
            mag = 10.0 ** float(self.rng.uniform(0.5, 300))
            self.max_huge = max(self.max_huge, mag)
            sign = 1.0 if self.rng.random() < 0.5 else -1.0
            return [(key, self._command(now, sign * mag, -sign * mag), env)]
        if cat == "stale":
            t = self._stale_tick()
            return [(key, self._command(t), self._env(t, CMD_TAG))]
        if cat == "future":
            t = self._future_tick()
            return [(key, self._command(t), self._env(t, CMD_TAG))]
        if cat == "duplicate":
            p = self._command(now, 0.2, 0.2)
            return [(key, p, env), (key, p, env)]
        if cat == "seq_mismatch":
            return [
                (key, self._command(now), self._env(int(self.rng.integers(0, 2**63)) * 2, CMD_TAG))
            ]
        if cat == "no_envelope":
            return [(key, self._command(now), None)]
        if cat == "bad_envelope":
            return [(key, self._command(now), self._bad_env())]
        raise ValueError(cat)

    def _vision(self, cat: str) -> list[Put]:
        cam = messages.CAMERAS[int(self.rng.integers(2))]
        key = messages.key(self.robot, f"camera/{cam}/image")
        now = self.tick()
        env = self._env(now)
        if cat == "random":
            return [(key, self._random(), env)]
        if cat == "truncated":
            return [(key, self._truncate(self._image(cam)), env)]
        if cat == "wrong_schema":  # parses cleanly, with fields RawImage does not have
            return [(key, self._goal(now), env)]
        if cat == "bad_image":
            kind = int(self.rng.integers(4))
            over: dict[str, Any] = [
                {"encoding": "bgr8"},
                {"step": 7},
                {"width": 2**31 - 1},
                {"height": 0},
            ][kind]
            return [(key, self._image(cam, **over), env)]
        if cat == "stale":
            t = self._stale_tick()
            return [(key, self._image(cam), self._env(t))]
        if cat == "future":
            t = self._future_tick()
            return [(key, self._image(cam), self._env(t))]
        if cat == "duplicate":
            p = self._image(cam)
            return [(key, p, env), (key, p, env)]
        if cat == "no_envelope":
            return [(key, self._image(cam), None)]
        if cat == "bad_envelope":
            return [(key, self._image(cam), self._bad_env())]
        raise ValueError(cat)

    def _explorer(self, cat: str) -> list[Put]:
        key = messages.key(self.robot, "vision/goal")
        now = self.tick()
        env = self._env(now)
        if cat == "random":
            return [(key, self._random(), env)]
        if cat == "truncated":
            return [(key, self._truncate(self._goal(now)), env)]
        if cat == "wrong_schema":  # parses cleanly, with fields VisionGoal does not have
            return [(key, self._clock(), env)]
        if cat == "non_finite":
            return [(key, self._goal(now, u=float("nan")), env)]
        if cat == "out_of_range":
            return [(key, self._goal(now, u=float(self.rng.choice([-3.0, 5.0, 1e300]))), env)]
        if cat == "stale":
            t = self._stale_tick()
            return [(key, self._goal(t), self._env(t))]
        if cat == "future":
            t = self._future_tick()
            return [(key, self._goal(t), self._env(t))]
        if cat == "duplicate":
            p = self._goal(now)
            return [(key, p, env), (key, p, env)]
        if cat == "no_envelope":
            return [(key, self._goal(now), None)]
        if cat == "bad_envelope":
            return [(key, self._goal(now), self._bad_env())]
        raise ValueError(cat)

    def _recorder(self, cat: str) -> list[Put]:
        now = self.tick()
        if cat == "other_robot":
            return [
                (
                    messages.key(self.other, "wheels/command"),
                    self._command(now, 1e9, -1e9),
                    self._env(now),
                )
            ]
        sub = (
            f"garbage/{int(self.rng.integers(4))}"
            if self.rng.random() < 0.5
            else "wheels/command/extra"
        )
        key = messages.key(self.robot, sub)
        if cat == "foreign_key":
            return [(key, self._random(), self._env(now))]
        if cat == "foreign_no_envelope":
            return [(key, self._random(), None)]
        raise ValueError(cat)
