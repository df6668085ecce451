"""The shipped ACL on real Zenoh sessions over loopback: only the controller's identity
commands the wheels; a valid but unprivileged identity still publishes its own topic
and sees the robot; bad or missing credentials get no link at all."""

from __future__ import annotations

import threading
import time
from collections import Counter

import zenoh

from controller import messages as m
from controller.bus import Node
from tests.security.conftest import bus, config, wait_until

N = 20


class Hal:
    """A hal-like peer with the shipped hal.json5: counts wheel commands by source."""

    def __init__(self) -> None:
        self.node = Node("hal", "r0", bus("hal"))
        self.commands: Counter[str] = Counter()
        self.goals: Counter[int] = Counter()
        self._lock = threading.Lock()

    @property
    def endpoint(self) -> str:
        return self.node.bus.listen[0]

    def __enter__(self) -> Hal:
        self.node.open()
        self.node.subscribe("wheels/command", self._on_command)
        self.node.subscribe("vision/goal", self._on_goal)
        self.node.announce()
        return self

    def __exit__(self, *exc: object) -> None:
        self.node.close()

    def _on_command(self, msg: m.WheelCommand, seq: int, stamp: int) -> None:
        with self._lock:
            self.commands[msg.source] += 1

    def _on_goal(self, msg: m.VisionGoal, seq: int, stamp: int) -> None:
        with self._lock:
            self.goals[msg.tick] += 1

    def links(self) -> int:
        return len(list(self.node.session.info.peers_zid()))


def test_only_the_controller_commands_the_wheels() -> None:
    with Hal() as hal:
        controller = Node("explorer", "r0", bus("controller", [hal.endpoint]))
        intruder = Node("vision", "r0", bus("vision", [hal.endpoint]))
        with controller, intruder:
            assert wait_until(lambda: hal.links() == 2), "controller and vision must get a link"
            states: list[int] = []
            controller.subscribe("wheels/state", lambda msg, seq, st: states.append(msg.tick))
            controller.announce()
            intruder.announce()

            # Both identities see the hal's subscriber: the ACL filters the puts, not
            # the discovery, so the intruder really sends its commands.
            c_pub = controller.publisher("wheels/command")
            i_pub = intruder.publisher("wheels/command")
            i_goal = intruder.publisher("vision/goal")
            assert wait_until(lambda: c_pub.matched and i_pub.matched and i_goal.matched)

            for k in range(N):
                i_pub.put(m.WheelCommand(tick=k, left=1.0, right=-1.0, source="intruder"))
            # Same link, same priority: once this goal is in, every command the intruder
            # sent before it has had its chance to arrive.
            i_goal.put(m.VisionGoal(tick=7))
            for k in range(N):
                c_pub.put(m.WheelCommand(tick=k, left=0.1, right=0.1, source="controller"))
                time.sleep(0.002)  # the shipped hal caps one link at 2000 commands/s

            assert wait_until(lambda: hal.goals[7] == 1 and hal.commands["controller"] == N)
            assert hal.commands == {"controller": N}
            assert hal.goals == {7: 1}
            assert hal.node.drops == {}  # refused by the ACL, not dropped as malformed

            # The hal's own outputs and presence still reach the peers it accepted.
            h_pub = hal.node.publisher("wheels/state")
            assert wait_until(lambda: h_pub.matched)
            h_pub.put(m.WheelStateMsg(tick=3))
            assert wait_until(lambda: states == [3])
            assert hal.node.alive_peers() == {"hal", "explorer", "vision"}
            assert controller.alive_peers() >= {"hal"}


def test_wrong_password_and_no_credentials_get_no_link() -> None:
    with Hal() as hal:
        wrong = zenoh.open(
            config(
                "controller",
                [hal.endpoint],
                **{"transport.auth.usrpwd.password": "not-the-password"},
            )
        )
        anonymous = zenoh.open(
            config(
                "controller",
                [hal.endpoint],
                **{
                    "transport.auth.usrpwd": {
                        "user": None,
                        "password": None,
                        "dictionary_file": None,
                    }
                },
            )
        )
        unknown = zenoh.open(
            config("controller", [hal.endpoint], **{"transport.auth.usrpwd.user": "strata-mallory"})
        )
        try:
            controller = Node("explorer", "r0", bus("controller", [hal.endpoint]))
            with controller:
                # The good one is in, with the same retry period the bad ones have had.
                assert wait_until(lambda: hal.links() == 1)
                pub = controller.publisher("wheels/command")
                assert wait_until(lambda: pub.matched)
                for s in (wrong, anonymous, unknown):
                    for k in range(5):
                        s.put(
                            m.key("r0", "wheels/command"),
                            m.encode(m.WheelCommand(tick=k, left=1.0, source="bad")),
                            attachment=m.pack_envelope(k, 0),
                        )
                pub.put(m.WheelCommand(tick=0, source="controller"))
                assert wait_until(lambda: hal.commands["controller"] == 1)
                time.sleep(0.5)  # give a straggler from a bad session the time to arrive
                assert hal.commands == {"controller": 1}
                assert hal.links() == 1
                for s in (wrong, anonymous, unknown):
                    assert list(s.info.peers_zid()) == []
        finally:
            for s in (wrong, anonymous, unknown):
                s.close()


def test_the_shipped_topology_carries_every_flow() -> None:
    """hal <- controller <- vision, recorder -> all: each link opened the way
    docs/security.md says, each accepted by the acceptor's shipped dictionary."""
    with Hal() as hal:
        controller = Node("explorer", "r0", bus("controller", [hal.endpoint]))
        with controller:
            vision = Node("vision", "r0", bus("vision", [hal.endpoint, controller.bus.listen[0]]))
            with vision:
                recorder = Node(
                    "recorder",
                    "r0",
                    bus("recorder", [hal.endpoint, controller.bus.listen[0], vision.bus.listen[0]]),
                )
                with recorder:
                    heard: Counter[str] = Counter()
                    lock = threading.Lock()

                    def on_any(sample: zenoh.Sample) -> None:
                        with lock:
                            heard[str(sample.key_expr)] += 1

                    recorder.subscribe_raw("strata/**", on_any)
                    goals: list[int] = []
                    controller.subscribe("vision/goal", lambda msg, seq, st: goals.append(msg.tick))
                    assert wait_until(lambda: hal.links() == 3)
                    pubs = {
                        "goal": vision.publisher("vision/goal"),
                        "cmd": controller.publisher("wheels/command"),
                        "state": hal.node.publisher("wheels/state"),
                    }
                    assert wait_until(lambda: all(p.matched for p in pubs.values()))
                    # A subscription reaches each publisher on its own link and in its own
                    # time (matched may already be true thanks to another subscriber):
                    # publish until every subscriber has heard.
                    want = {
                        m.key("r0", t) for t in ("vision/goal", "wheels/command", "wheels/state")
                    }

                    def publish_round() -> bool:
                        pubs["goal"].put(m.VisionGoal(tick=5))
                        pubs["cmd"].put(m.WheelCommand(tick=5, source="controller"))
                        pubs["state"].put(m.WheelStateMsg(tick=5))
                        time.sleep(0.05)
                        with lock:
                            return (
                                set(heard) == want
                                and bool(goals)
                                and hal.commands["controller"] >= 1
                            )

                    assert wait_until(publish_round), (dict(heard), goals, hal.commands)
                    assert set(goals) == {5} and set(hal.commands) == {"controller"}
