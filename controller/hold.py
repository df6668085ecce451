"""Holding a reached target: what drives the robot after it first reaches the target
state, and when a target counts as *reached and held*.

Reaching is one observation within the tolerance (:func:`controller.task.reached`);
the robot then still moves (the strategy drove it there at speed), and with zero
torque it coasts out of the tolerance in 0.2-0.4 s. A task succeeds when the target
is *reached and held*: the observations stay within the tolerance for ``hold_s``
seconds of robot time without a break (:class:`HoldJudge`).

After the first reach a :class:`HoldLaw` drives (``[task] hold``):

- ``servo`` (default): a visual servo on the target's features. The error of each
  camera that sees the goal at the target, its centroid minus the target's, drives a
  turn (u) and a forward/backward push (v), damped by the error's change per tick, so
  only the vision is needed (the learner peer sees nothing else) and the same law runs
  in ``strata evaluate``, the demo, the distributed task and on the robot. The signs
  are the cameras' mounting: turning left moves the goal to larger u in both images,
  driving towards it to larger v (measured at every named target pose, docs/
  evaluation.md "Holding the target"). The servo uses every camera that sees the goal
  now and at the target; only where none does (or, if given, an error exceeds
  ``near``) the strategy drives again (a re-approach). No distance gate by default: a
  reach while turning fast (the CAN loop's test) took the robot past a 4-half-cell
  gate in 3 ticks, and the strategy then drove it away; the servo alone turns back.
- ``coast``: zero torque (what the task did before holding existed);
- ``strategy``: the strategy goes on as if the target were not reached.

The alternatives were measured (braking on the wheels' measured velocity too, which
the sim and the ODrive expose but the learner does not see): docs/evaluation.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from controller.task import DEFAULT_TOL, Features, reached

HOLD_LAWS = ("servo", "coast", "strategy")

#: the servo's gains: normalised torque per unit of centroid error, and per unit of
#: error change per second (damping); each push clamped to +-MAX_PUSH
GAIN = 5.0
DAMPING = 0.3 * GAIN
#: the omni camera's v (distance) counts less than the wide camera's: it changes 4-5x
#: less per metre, so it would dominate the error while adding little resolution
OMNI_V_WEIGHT = 0.3
MAX_PUSH = 0.5


class HoldLaw:
    """Torques that keep the robot at ``target`` (see the module's docstring).

    :meth:`torques` returns None where the strategy should drive instead (the servo
    cannot: goal not seen, or too far from the target's features)."""

    def __init__(
        self,
        target: Features,
        period_s: float,
        kind: str = "servo",
        tol: float = DEFAULT_TOL,
        near: float | None = None,
    ) -> None:
        if kind not in HOLD_LAWS:
            raise ValueError(f"unknown hold law {kind!r}; known: {', '.join(HOLD_LAWS)}")
        self.target, self.period_s, self.kind, self.tol = target, float(period_s), kind, tol
        self.near = math.inf if near is None else float(near)
        self._prev: tuple[float, float] | None = None

    def error(self, now: Features) -> tuple[float, float, float] | None:
        """(u error, weighted v error, largest |error| of any camera) over the cameras
        that see the goal now and at the target, or None where none does."""
        eu = ev = worst = 0.0
        n = 0
        for a, b, wv in (
            (now.wide, self.target.wide, 1.0),
            (now.omni, self.target.omni, OMNI_V_WEIGHT),
        ):
            if a is None or b is None:
                continue
            du, dv = a[0] - b[0], a[1] - b[1]
            eu, ev, n = eu + du, ev + wv * dv, n + 1
            worst = max(worst, abs(du), abs(dv))
        return (eu, ev, worst) if n else None

    def torques(self, now: Features) -> tuple[float, float] | None:
        if self.kind == "coast":
            return 0.0, 0.0
        if self.kind == "strategy":
            return None
        e = self.error(now)
        if e is None or e[2] > self.near:
            self._prev = None
            return None
        eu, ev, _ = e
        if self._prev is None:
            du = dv = 0.0
        else:
            du, dv = (eu - self._prev[0]) / self.period_s, (ev - self._prev[1]) / self.period_s
        self._prev = (eu, ev)
        turn = _clamp(-GAIN * eu - DAMPING * du)  # + turns left
        fwd = _clamp(-2 * GAIN * ev - DAMPING * dv)  # + drives forward
        return fwd - turn, fwd + turn


def _clamp(v: float) -> float:
    return max(-MAX_PUSH, min(MAX_PUSH, v)) if math.isfinite(v) else 0.0


class HoldJudge:
    """Reached, and reached and held: fed every observation's verdict in order.

    ``first_reach``: the first observation within the tolerance (the old one-tick
    success); held time is the span of a run of consecutive observations within it,
    (last - first) ticks; :attr:`held` once a run spans ``hold_ticks`` (``hold_s`` /
    period, rounded; 0: held at the first reach, the one-tick test)."""

    def __init__(self, hold_ticks: int) -> None:
        self.hold_ticks = max(0, int(hold_ticks))
        self.first_reach: int | None = None
        self.held_tick: int | None = None  # the observation that completed the hold
        self.best_ticks = 0  # the longest run's span so far, ticks
        self.runs = 0  # runs within the tolerance (1 + times it was left and regained)
        self._run_start: int | None = None

    @classmethod
    def for_seconds(cls, hold_s: float, period_s: float) -> HoldJudge:
        return cls(round(hold_s / period_s))

    @property
    def reached(self) -> bool:
        return self.first_reach is not None

    @property
    def held(self) -> bool:
        return self.held_tick is not None

    def update(self, tick: int, ok: bool) -> bool:
        """This observation's verdict; returns True on the one that completes the hold."""
        if not ok:
            self._run_start = None
            return False
        if self.first_reach is None:
            self.first_reach = tick
        if self._run_start is None:
            self._run_start = tick
            self.runs += 1
        span = tick - self._run_start
        self.best_ticks = max(self.best_ticks, span)
        if self.held_tick is None and span >= self.hold_ticks:
            self.held_tick = tick
            return True
        return False


def judge_for(
    target: Features, tol: float, hold_s: float, period_s: float
) -> tuple[HoldJudge, Callable[[Features], bool]]:
    """A fresh judge and the per-observation test it is fed with."""
    return HoldJudge.for_seconds(hold_s, period_s), lambda f: reached(f, target, tol)
