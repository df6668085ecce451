"""The one episode loop on a :class:`~controller.sim.session.SimSession`.

Every in-process run of a policy goes through here: the evaluation's episodes, the
random and layer exploration of ``strata train-sim``, the Gymnasium environment's
steps. One tick is always: observe (the cameras and the vision), judge the target
(if there is one), ask the policy, apply its torques, advance the world one control
period. The order matters for reproducibility: rendering a camera may draw noise from
the world's random generator, so a loop that observed once more, or before instead of
after advancing, would give other data from the same seed.

:class:`Episode` is that tick, for a caller that owns the loop (the Gymnasium env's
``step``); :func:`run_episode` is the loop itself.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from controller.hold import HoldJudge
from controller.sim.session import Observation, SimSession
from controller.task import DEFAULT_TOL, Features, Target, reached

#: a policy maps the current features and the tick (0, 1, ...) to normalised torques
Policy = Callable[[Features, int], tuple[float, float]]


@dataclass
class EpisodeResult:
    """What an episode did: reached and held or not, after how long (robot s, ticks).

    ``success``: reached and held (``hold_s``; with 0 the one-tick test); ``reached``:
    the one-tick test held at some observation, first at ``reach_time_s``; ``held_s``:
    the longest unbroken span within the tolerance."""

    success: bool
    time_s: float
    ticks: int
    start: tuple[float, float, float] | None  # x, y (m), yaw (rad); None: where it was
    path: list[tuple[float, float]] = field(default_factory=list)  # (x, y) m, one per observation
    info: list[Any] = field(default_factory=list)  # what ``keep()`` returned per tick
    reached: bool = False
    reach_time_s: float | None = None
    held_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "success": self.success,
            "time_s": self.time_s,
            "ticks": self.ticks,
            "start": None if self.start is None else list(self.start),
            "reached": self.reached,
            "reach_time_s": self.reach_time_s,
            "held_s": self.held_s,
        }


class Episode:
    """One episode's state on ``session``: :meth:`observe`, then :meth:`step` and
    :meth:`observe` again, as often as wanted.

    ``start``: place the robot there first (the world restored to its start state).
    ``target``: :attr:`done` tells, after each observation, whether it is reached
    (within ``tol``) and held for ``hold_s`` (robot s; 0: reached on one observation);
    :attr:`judge` keeps the first reach and the hold. ``track_path``: keep the robot's
    (x, y) at every observation.
    """

    def __init__(
        self,
        session: SimSession,
        *,
        target: Target | None = None,
        tol: float = DEFAULT_TOL,
        start: tuple[float, float, float] | None = None,
        track_path: bool = False,
        hold_s: float = 0.0,
    ) -> None:
        self.session, self.target, self.tol, self.track_path = session, target, tol, track_path
        self.judge = HoldJudge.for_seconds(hold_s, session.period_s)
        self.in_tolerance = False  # the last observation's one-tick verdict
        if start is not None:
            session.place(*start)
        self.ticks = 0
        self.done = False
        self.last: Observation | None = None
        self.path: list[tuple[float, float]] = []

    def observe(self) -> Observation:
        """Read the cameras and the vision; judge the target."""
        self.last = self.session.observe()
        if self.track_path:
            x, y, _ = self.session.pose()
            self.path.append((x, y))
        if self.target is not None:
            self.in_tolerance = reached(self.last.features, self.target.features, self.tol)
            self.judge.update(self.ticks, self.in_tolerance)
            self.done = self.judge.held
        return self.last

    def step(self, left: float, right: float) -> None:
        """Apply normalised torques (clamped to [-1, 1]) and advance one control period."""
        self.session.act(left, right)
        self.session.advance()
        self.ticks += 1


def run_episode(
    session: SimSession,
    policy: Policy,
    *,
    max_ticks: int,
    target: Target | None = None,
    tol: float | None = None,
    start: tuple[float, float, float] | None = None,
    track_path: bool = False,
    keep: Callable[[], Any] | None = None,
    on_tick: Callable[[int], None] | None = None,
    hold_s: float = 0.0,
) -> EpisodeResult:
    """Run ``policy`` for at most ``max_ticks`` control periods.

    With a ``target`` the episode ends on the observation that reaches it (with
    ``hold_s`` > 0: that completes an unbroken ``hold_s`` within its tolerance, the
    policy driving on after the first reach), and the
    state after the last tick is observed and judged too (``max_ticks + 1``
    observations at most); without one it runs exactly ``max_ticks`` ticks of observe,
    act, advance (no observation after the last). ``keep()`` is called after each
    policy call and its value kept in ``info``; ``on_tick(k)`` after tick ``k`` has
    advanced the world (progress bars).
    """
    ep = Episode(
        session,
        target=target,
        tol=DEFAULT_TOL if tol is None else tol,
        start=start,
        track_path=track_path,
        hold_s=hold_s,
    )
    res = EpisodeResult(False, 0.0, 0, start)
    k = 0
    while target is not None or k < max_ticks:
        obs = ep.observe()
        if ep.done:
            res.success = True
            break
        if k == max_ticks:
            break
        left, right = policy(obs.features, k)
        if keep is not None:
            res.info.append(keep())
        ep.step(left, right)
        if on_tick is not None:
            on_tick(k)
        k += 1
    res.ticks, res.time_s, res.path = k, k * session.period_s, ep.path
    j = ep.judge
    res.reached, res.held_s = j.reached, j.best_ticks * session.period_s
    res.reach_time_s = None if j.first_reach is None else j.first_reach * session.period_s
    return res
