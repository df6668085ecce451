from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import pytest

from controller.bus import BusOptions, Node, free_port, loopback_endpoint


def wait_until(pred: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


@pytest.fixture
def node_pair() -> Iterator[tuple[Node, Node]]:
    """Two real Zenoh peers in this process on loopback, multicast off."""
    a_end = loopback_endpoint(free_port())
    a = Node("test-a", "r0", BusOptions([a_end], []))
    b = Node("test-b", "r0", BusOptions([loopback_endpoint(free_port())], [a_end]))
    with a, b:
        yield a, b
