"""Sessions built from the shipped deploy/security configs, on loopback only."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from controller.bus import BusOptions, free_port, loopback_endpoint, zenoh_config
from tests.util import wait_until  # noqa: F401 - re-exported for the tests here

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy" / "security"


def shipped(name: str) -> str:
    return str(DEPLOY / f"{name}.json5")


def bus(name: str, connect: list[str] | None = None) -> BusOptions:
    """What `strata node ... --zenoh-config deploy/security/NAME.json5 --listen E
    --connect ...` hands to the bus: the shipped file with the endpoints inserted over
    its placeholders. Every session listens on a fresh loopback port, so no test binds
    the files' fixed placeholder ports."""
    return BusOptions([loopback_endpoint(free_port())], list(connect or []), shipped(name))


def config(name: str, connect: list[str] | None = None, **overrides: object) -> zenoh.Config:
    """A raw zenoh.Config from the shipped file, endpoints filled in, plus overrides
    (key path -> JSON value) for the negative cases."""
    cfg = zenoh_config(bus(name, connect))
    for key, value in overrides.items():
        cfg.insert_json5(key.replace(".", "/"), json.dumps(value))
    return cfg


@pytest.fixture(autouse=True)
def _from_checkout(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    # The shipped files name their dictionaries relative to the checkout, as a peer
    # started from it sees them.
    monkeypatch.chdir(ROOT)
    yield
