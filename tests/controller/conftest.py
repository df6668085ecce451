from __future__ import annotations

from collections.abc import Iterator

import pytest

from controller.bus import BusOptions, Node, free_port, loopback_endpoint
from tests.util import wait_until  # noqa: F401 - re-exported for the tests here


@pytest.fixture
def node_pair() -> Iterator[tuple[Node, Node]]:
    """Two real Zenoh peers in this process on loopback, multicast off."""
    a_end = loopback_endpoint(free_port())
    a = Node("test-a", "r0", BusOptions([a_end], []))
    b = Node("test-b", "r0", BusOptions([loopback_endpoint(free_port())], [a_end]))
    with a, b:
        yield a, b
