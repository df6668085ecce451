"""What a peer serving several robots (the learner, the recorder) needs beyond one
robot's :class:`~controller.bus.Node`: its liveliness token on every robot's key (each
robot's hal waits for the peers of its own robot) and publishers on another robot's
keys."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import zenoh

from controller import messages
from controller.bus import Node, Publisher

#: the MCAP metadata record naming a log's robots (written only for several)
ROBOTS_METADATA_NAME = "strata.robots"


@contextlib.contextmanager
def announce_for(node: Node, robots: list[str]) -> Iterator[None]:
    """Declare ``node``'s liveliness as a peer of every robot in ``robots`` (its own
    robot's token as :meth:`Node.announce` does), undeclared again on exit."""
    node.announce()
    tokens = [
        node.session.liveliness().declare_token(messages.alive_key(r, node.name))
        for r in robots
        if r != node.robot
    ]
    try:
        yield
    finally:
        for t in tokens:
            with contextlib.suppress(Exception):  # the session may be closing already
                t.undeclare()


def publisher_for(node: Node, robot: str, topic: str) -> Publisher:
    """A publisher on ``strata/<robot>/<topic>`` (blocking, reliable, as
    :meth:`Node.publisher` declares them) in ``node``'s session."""
    if robot == node.robot:
        return node.publisher(topic)
    pub = node.session.declare_publisher(
        messages.key(robot, topic),
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )
    return Publisher(pub, topic, node.keys)
