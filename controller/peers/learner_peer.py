"""The learner peer (``strata node learner``): the layered learner on the bus.

It answers every ``vision/goal`` tick with a ``wheels/command`` for that tick
(lockstep), and publishes, every step, each built layer's goal activations and which
module is active (``learner/activations``) and every change of the hierarchy
(``learner/events``), so that all of it lands in the MCAP log.

Modes (``--mode``):

- ``explore --level 0``: random torques held for random durations (the paper's random
  motion, :class:`~controller.peers.explorer_peer.RandomHold`); the frames it saw are
  cut into bottom-layer transitions and written to ``--data-out`` at the end.
- ``explore --level L`` (L >= 1): random activation of the settled modules of layer
  L-1, each running its greedy policy down to the torques
  (:class:`~controller.learning.Explorer`, ALGORITHM.md 5); the upper transitions go to
  ``--data-out``.
- ``task``: the strategy of paper 2.2.5 towards ``--target`` (a name in the
  ``--targets`` JSON file written by :func:`controller.task.save_targets`), from
  ``--start x,y,yaw`` requested through the hal's ``sim/place`` query first.
- ``build``: only the build below, then zero torques (a short phase between
  explorations, so the run's log holds the build's events).

``--build-level L --build-data FILE``: before the first tick (the hal waits for this
peer's liveliness token, which is declared only after it), build layer L by
self-distribution from the stored transitions, publish every add / move / delete and
a ``layer_built`` summary, and save the hierarchy atomically to ``--hierarchy``. The
heavy fitting thus runs between lockstep phases, never inside one; it logs a
heartbeat while it runs. The hierarchy is saved again at the end of every phase.

No vision for ``--vision-timeout`` seconds (wall): the peer commands zero torques,
saying why in the log and in the command's ``source``; an unknown state (no camera
sees the goal) is not that: it is a state the learner handles.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from controller import messages
from controller.bus import BusOptions, Node
from controller.config import learning_config
from controller.learning import (
    FeatureFrame,
    Hierarchy,
    ModuleEvent,
    TaskStrategy,
    Transitions,
    bottom_state,
    bottom_transitions,
    load,
    save,
)
from controller.learning.errors import LearningError
from controller.peers.explorer_peer import RandomHold
from controller.task import DEFAULT_TOL, Features, load_targets, reached
from hal.errors import ConfigError

log = logging.getLogger(__name__)

MODES = ("explore", "task", "build")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The learner's flags on the ``strata node`` sub-parser."""
    g = p.add_argument_group("learner")
    g.add_argument(
        "--mode", choices=MODES, default="explore", help="learner: explore, task or build"
    )
    g.add_argument(
        "--level",
        type=int,
        default=0,
        help="learner explore: the layer to gather experience for (0: random torques)",
    )
    g.add_argument("--hierarchy", help="learner: the hierarchy file (.npz) to load and save")
    g.add_argument("--data-out", help="learner explore: write the gathered transitions here (.npz)")
    g.add_argument(
        "--build-level", type=int, help="learner: build this layer before the first tick"
    )
    g.add_argument("--build-data", help="learner: transitions (.npz) to build --build-level from")
    g.add_argument(
        "--max-passes", type=int, default=5, help="learner: self-distribution passes (default 5)"
    )
    g.add_argument("--targets", help="learner task: targets JSON (controller.task.save_targets)")
    g.add_argument(
        "--target", default="front", help="learner task: the target's name (default front)"
    )
    g.add_argument(
        "--start", help="learner task: start pose x,y,yaw (m, m, rad) placed via sim/place"
    )
    g.add_argument(
        "--wait-recorder",
        action="store_true",
        help="learner: wait (up to 10 s) for the recorder before publishing anything",
    )
    g.add_argument(
        "--vision-timeout",
        type=float,
        default=1.0,
        help="learner: no vision for this long (s, wall): command zero torques",
    )


# -- files ------------------------------------------------------------------------------
def save_transitions(tr: Transitions, path: str | Path) -> Path:
    """Write transitions as an ``.npz`` (one array per field), via a rename."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp.npz")
    np.savez(tmp, **{f: getattr(tr, f) for f in Transitions.FIELDS})
    tmp.replace(p)
    return p


def load_transitions(path: str | Path) -> Transitions:
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            return Transitions(*(z[f] for f in Transitions.FIELDS))
    except (OSError, KeyError, ValueError) as exc:
        raise ConfigError(f"cannot read transitions from {p}: {exc}") from None


def parse_pose(text: str) -> tuple[float, float, float]:
    try:
        x, y, yaw = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--start must be x,y,yaw (m, m, rad), got {text!r}") from None
    if not all(math.isfinite(v) for v in (x, y, yaw)):
        raise ConfigError(f"--start must be finite, got {text!r}")
    return x, y, yaw


def event_detail(ev: ModuleEvent) -> str:
    return json.dumps(ev.to_dict(), default=float)


# -- the peer ---------------------------------------------------------------------------
class LearnerPeer:
    """The state of one learner run; :meth:`on_vision` is called from the bus thread."""

    def __init__(self, cfg: dict[str, Any], node: Node, args: argparse.Namespace) -> None:
        self.cfg = cfg
        self.node = node
        self.args = args
        self.mode = args.mode
        self.period_s = float(cfg["hal"]["period_s"])
        self.lcfg = learning_config(cfg)
        self.cams = self.lcfg.bottom.cameras
        self.grid_n = self.lcfg.bottom.grid_n
        self.h: Hierarchy | None = None
        self.lock = threading.Lock()
        self.last_vision = time.monotonic()
        self.last_tick = -1
        self.blind = False
        self.frames: list[FeatureFrame] = []
        self.random: RandomHold | None = None
        self.explorer: Any = None
        self.strategy: TaskStrategy | None = None
        self.start_tick: int | None = None  # task: the tick the start pose was placed at
        self.reached_tick: int | None = None
        self.at_node_tick: int | None = None  # task: first tick the strategy said at_target
        self.level = int(args.level)
        self.cmd_pub = node.publisher("wheels/command")
        self.act_pub = node.publisher("learner/activations")
        self.ev_pub = node.publisher("learner/events")

    # -- setup ----------------------------------------------------------------------
    def event(
        self,
        kind: str,
        layer: int = 0,
        module: int = -1,
        state: int = -1,
        detail: dict[str, Any] | str | None = None,
        tick: int | None = None,
    ) -> None:
        now = time.time_ns()
        detail_json = detail if isinstance(detail, str) else json.dumps(detail or {}, default=float)
        self.ev_pub.put(
            messages.LearnerEvent(
                tick=max(0, self.last_tick if tick is None else tick),
                stamp_ns=now,
                kind=kind,
                layer=layer,
                module=module,
                state=state,
                detail_json=detail_json,
            ),
            stamp_ns=now,
        )

    def load_hierarchy(self) -> None:
        path = self.args.hierarchy
        if path and Path(path).is_file():
            self.h = load(path)
            log.info(
                "learner: loaded hierarchy %s: %s modules per layer",
                path,
                [L.n_modules for L in self.h.layers],
            )
        else:
            self.h = Hierarchy(self.lcfg)

    def build(self) -> None:
        """Build layer --build-level from --build-data, publish its events, save."""
        level, data = self.args.build_level, self.args.build_data
        if level is None:
            return
        if not data:
            raise ConfigError("--build-level needs --build-data FILE")
        assert self.h is not None
        tr = load_transitions(data)
        log.info(
            "learner: building layer %d from %d transitions (%.0f s of robot time)",
            level,
            len(tr),
            float(tr.dt.sum()),
        )
        t0 = time.monotonic()
        done = threading.Event()

        def heartbeat() -> None:
            while not done.wait(5.0):
                log.info(
                    "learner: still building layer %d, %.0f s so far", level, time.monotonic() - t0
                )

        hb = threading.Thread(target=heartbeat, daemon=True)
        hb.start()
        try:
            rep = self.h.build_layer(level, tr, max_passes=self.args.max_passes)
        finally:
            done.set()
        wall = time.monotonic() - t0
        for ev in rep.events:
            self.event(ev.kind, ev.layer, ev.module_id, ev.goal, event_detail(ev), tick=0)
        # count_steps are pass * N + n: turn them into robot time of exploration
        cum = np.concatenate([[0.0], np.cumsum(tr.dt)])
        N = len(tr)
        times = [float(p // N * cum[-1] + cum[min(p % N + 1, N)]) for p in rep.count_steps]
        L = self.h.layers[level]
        self.event(
            "layer_built",
            level,
            -1,
            -1,
            {
                "level": level,
                "n_modules": rep.n_modules,
                "passes": rep.passes,
                "settled": rep.settled,
                "kinds": rep.kinds(),
                "counts": rep.counts,
                "count_steps": rep.count_steps,
                "count_times_s": times,
                "n_transitions": N,
                "data_s": float(cum[-1]),
                "goals": [int(x) for x in L.goals],
                "ids": [int(x) for x in L.ids],
                "build_wall_s": wall,
            },
            tick=0,
        )
        log.info(
            "learner: layer %d built in %.1f s: %d modules, %d passes, settled=%s, %s",
            level,
            wall,
            rep.n_modules,
            rep.passes,
            rep.settled,
            rep.kinds(),
        )
        self.save()

    def save(self) -> None:
        if self.h is not None and self.h.layers and self.args.hierarchy:
            save(self.h, self.args.hierarchy)

    def prepare(self) -> None:
        """Set up the mode's policy once the hierarchy is ready."""
        assert self.h is not None
        seed = self.lcfg.seed
        if self.mode == "explore" and self.level == 0:
            ex = self.cfg["explorer"]
            self.random = RandomHold(seed, self.period_s, ex["hold_min_s"], ex["hold_max_s"])
        elif self.mode == "explore":
            if self.level != len(self.h.layers):
                raise ConfigError(
                    f"explore --level {self.level} needs layers 0..{self.level - 1} "
                    f"built; the hierarchy has {len(self.h.layers)}"
                )
            self.explorer = self.h.explorer(self.level)
        elif self.mode == "task":
            if not self.args.targets:
                raise ConfigError("task mode needs --targets FILE")
            targets = {t.name: t for t in load_targets(self.args.targets)}
            if self.args.target not in targets:
                raise ConfigError(
                    f"target {self.args.target!r} not in {self.args.targets}; "
                    f"known: {', '.join(targets)}"
                )
            t = targets[self.args.target]
            st = bottom_state(t.features.views(), self.cams, self.grid_n)
            if st is None:
                raise ConfigError(f"target {t.name!r}: no camera sees the goal there")
            self.strategy = TaskStrategy(self.h, st)
            self.target = t
            self.event(
                "task_start",
                self.h.top,
                -1,
                -1,
                {
                    "target": t.to_dict(),
                    "candidates": self.strategy.candidates,
                    "candidate_ids": [
                        int(self.h.layers[lv].ids[m])
                        for lv, m in enumerate(self.strategy.candidates)
                    ],
                    "target_g": self.strategy.target_g,
                    "theta_q": self.strategy.theta_q,
                    "start": self.args.start,
                },
            )

    def place_start(self) -> None:
        """Ask the hal to place the robot at --start; retried until it answers."""
        pose = parse_pose(self.args.start)
        payload = json.dumps({"x": pose[0], "y": pose[1], "yaw": pose[2]})
        deadline = time.monotonic() + 30.0
        while not self.node.stop.is_set() and time.monotonic() < deadline:
            for reply in self.node.session.get(
                self.node.key("sim/place"), payload=payload, timeout=5.0
            ):
                ok = getattr(reply, "ok", None)
                if ok is None:
                    continue
                ans = json.loads(ok.payload.to_bytes())
                if "error" in ans:
                    log.error("learner: sim/place refused %s: %s", pose, ans["error"])
                    self.event("place_failed", detail=ans)
                    self.start_tick = -1
                    return
                with self.lock:
                    self.start_tick = int(ans["tick"])
                self.event(
                    "placed", detail={"pose": pose, "tick": int(ans["tick"])}, tick=int(ans["tick"])
                )
                log.info("learner: robot placed at %s at tick %d", pose, ans["tick"])
                return
            time.sleep(0.1)
        log.error("learner: no answer to sim/place; the task runs from where the robot is")
        with self.lock:
            self.start_tick = 0

    # -- every tick -----------------------------------------------------------------
    def command(self, tick: int, left: float, right: float, source: str) -> None:
        now = time.time_ns()
        self.cmd_pub.put(
            messages.WheelCommand(tick=tick, stamp_ns=now, left=left, right=right, source=source),
            seq=tick,
            stamp_ns=now,
        )

    def on_vision(self, msg: Any, seq: int, stamp_ns: int) -> None:
        tick = int(msg.tick)
        with self.lock:
            self.last_vision = time.monotonic()
            self.last_tick = tick
            if self.blind:
                log.warning("learner: vision is back at tick %d", tick)
                self.blind = False
            feats = Features.from_message(msg)
            views = feats.views()
            bottom = bottom_state(views, self.cams, self.grid_n)
            left, right, source, layers = self.step(tick, views, bottom, feats)
        self.command(tick, left, right, source)
        self.act_pub.put(
            messages.Activations(tick=tick, stamp_ns=time.time_ns(), mode=source, layers=layers),
            seq=tick,
        )

    def step(
        self, tick: int, views: dict[str, Any], bottom: Any, feats: Features | None = None
    ) -> tuple[float, float, str, list[Any]]:
        """This tick's torques, the command's source, and each layer's activation record."""
        h = self.h
        assert h is not None
        if self.random is not None:
            left, right = self.random.act(tick)
            self.frames.append(FeatureFrame(views, (left, right), self.period_s))
            return left, right, "explore0", self.layer_records(bottom, {})
        if self.explorer is not None:
            st = self.explorer.step(bottom, self.period_s)
            if st.ended:
                pass  # the explorer keeps the transition; outcome counts go in the summary
            active: dict[int, tuple[int, int]] = {}
            if st.lower_index is not None:
                _, chain = h.act(self.level - 1, st.lower_index, bottom)
                active = {lv: (m, -1) for lv, m in chain}
            return (
                st.torques[0],
                st.torques[1],
                f"explore{self.level}",
                self.layer_records(bottom, active),
            )
        if self.strategy is not None:
            if self.start_tick is None or tick < self.start_tick:
                return 0.0, 0.0, "task:placing", self.layer_records(bottom, {})
            if self.reached_tick is not None:
                return 0.0, 0.0, "task:reached", self.layer_records(bottom, {})
            d = self.strategy.decide(bottom)
            t_s = (tick - self.start_tick) * self.period_s
            if d.at_target and self.at_node_tick is None:
                # the strategy's own test: a nearest node in common with the target state
                self.at_node_tick = tick
                self.event(
                    "at_target_node",
                    detail={"tick": tick, "time_s": t_s, "target": self.args.target},
                    tick=tick,
                )
            # The task is judged on the target state itself (controller.task.reached: the
            # same cameras see the goal, each within half a grid cell), as strata evaluate does.
            if feats is not None and reached(feats, self.target.features, DEFAULT_TOL):
                self.reached_tick = tick
                self.event(
                    "reached",
                    detail={
                        "tick": tick,
                        "time_s": t_s,
                        "target": self.args.target,
                        "tol": DEFAULT_TOL,
                    },
                    tick=tick,
                )
                log.info(
                    "learner: target %s reached at tick %d (%.1f s)", self.args.target, tick, t_s
                )
                return 0.0, 0.0, "task:reached", self.layer_records(bottom, {})
            # every layer's activations here (the strategy fills only the layers it asked)
            recs = self.layer_records(bottom, {})
            for ld, rec in zip(d.layers, recs, strict=False):
                rec.active_module = -1 if ld.active_id is None else int(ld.active_id)
                rec.q_active = float(ld.candidate_q) if ld.considered else math.nan
                rec.target_module = -1 if ld.candidate_id is None else int(ld.candidate_id)
            return d.torques[0], d.torques[1], f"task:L{d.chosen_level}", recs
        return 0.0, 0.0, self.mode, self.layer_records(bottom, {})

    def layer_records(self, bottom: Any, active: dict[int, tuple[int, int]]) -> list[Any]:
        """Every built layer's goal activations here; ``active``: level -> (index, target index)."""
        h = self.h
        assert h is not None
        if not h.layers:
            return []
        states = h.states(bottom)
        out = []
        for lv, L in enumerate(h.layers):
            s = states[lv]
            g = L.activations(s) if s is not None else np.zeros(L.n_modules)
            m = active.get(lv, (-1, -1))[0]
            q = float(L.max_q(s)[m]) if (s is not None and m >= 0) else math.nan
            out.append(
                messages.LayerActivation(
                    layer=lv,
                    goal_activation=[float(x) for x in g],
                    active_module=int(L.ids[m]) if m >= 0 else -1,
                    q_active=q,
                    target_module=-1,
                )
            )
        return out

    # -- watchdog and end -----------------------------------------------------------
    def watchdog(self) -> None:
        """No vision for a while: no state, so no motion. Zero commands until it is back."""
        timeout = float(self.args.vision_timeout)
        while not self.node.stop.wait(min(0.1, timeout / 2)):
            with self.lock:
                stale = time.monotonic() - self.last_vision
                if stale < timeout or self.last_tick < 0:
                    continue
                if not self.blind:
                    log.warning(
                        "learner: no vision for %.1f s (last tick %d): commanding zero torques",
                        stale,
                        self.last_tick,
                    )
                    self.blind = True
                tick = self.last_tick + 1
            self.command(tick, 0.0, 0.0, "learner:no-vision")

    def finish(self) -> dict[str, Any]:
        """Write the phase's data and the hierarchy; a summary for the log."""
        out: dict[str, Any] = {"mode": self.mode, "level": self.level, "last_tick": self.last_tick}
        if self.random is not None:
            tr = bottom_transitions(self.frames, self.lcfg.bottom)
            out.update(
                frames=len(self.frames),
                transitions=len(tr),
                visible=sum(1 for f in self.frames if any(v is not None for v in f.views.values())),
            )
            if self.args.data_out:
                save_transitions(tr, self.args.data_out)
        if self.explorer is not None:
            tr = self.explorer.transitions()
            out.update(transitions=len(tr), outcomes=dict(self.explorer.outcomes))
            if self.args.data_out:
                save_transitions(tr, self.args.data_out)
        if self.strategy is not None:
            out.update(
                start_tick=self.start_tick,
                reached_tick=self.reached_tick,
                at_target_node_tick=self.at_node_tick,
            )
        self.save()
        return out


def run(cfg: dict[str, Any], bus: BusOptions, args: argparse.Namespace) -> int:
    node = Node("learner", cfg["robot"]["id"], bus)
    node.install_signal_handlers()
    with node:
        peer = LearnerPeer(cfg, node, args)
        try:
            peer.load_hierarchy()
            if args.wait_recorder:
                # the build's and the task's first events must reach the recorder
                node.wait_for_peers(["recorder"], 10.0)
                time.sleep(0.3)
            if args.build_level is not None:
                peer.build()
            peer.prepare()
        except (LearningError, ConfigError) as exc:
            log.error("learner: %s", exc)
            return 2
        node.subscribe("vision/goal", peer.on_vision)
        node.announce()
        threading.Thread(target=peer.watchdog, daemon=True).start()
        if peer.strategy is not None:
            if args.start:
                threading.Thread(target=peer.place_start, daemon=True).start()
            else:
                peer.start_tick = 0
        node.stop.wait()
        with peer.lock:
            summary = peer.finish()
        peer.event("phase_end", detail=summary)
        time.sleep(0.2)
        log.info("learner: %s; drops %s", json.dumps(summary, default=str), node.drop_summary())
    return 0
