"""Shared fixtures: real PyBullet worlds (DIRECT mode), connected once per module."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from sim_backend.world import SimWorld, load_world


@pytest.fixture(scope="module")
def world() -> Iterator[SimWorld]:
    w = SimWorld(load_world(None), seed=0)
    w.connect()
    yield w
    w.close()
