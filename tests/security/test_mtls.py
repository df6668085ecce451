"""Mutual TLS instead of passwords: certificates made by the shipped make-certs.sh,
the shipped hal ACL matching their common names. Skipped without openssl."""

from __future__ import annotations

import json
import shutil
import subprocess
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
import zenoh

from controller import messages as m
from controller.bus import free_port
from controller.security import describe, may_put
from tests.security.conftest import DEPLOY, shipped, wait_until

pytestmark = pytest.mark.skipif(
    shutil.which("openssl") is None or shutil.which("sh") is None,
    reason="openssl CLI (and sh) needed to make test certificates",
)


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("certs")
    subprocess.run(
        ["sh", str(DEPLOY / "make-certs.sh"), str(out / "good")],
        check=True,
        capture_output=True,
        timeout=60,
    )
    # A second authority that signs a certificate claiming to be the controller.
    subprocess.run(
        ["sh", str(DEPLOY / "make-certs.sh"), str(out / "rogue"), "controller"],
        check=True,
        capture_output=True,
        timeout=60,
    )
    return out


def tls_config(
    name: str,
    certs: Path,
    *,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    cert_name: str | None = None,
    ca: str = "good",
) -> zenoh.Config:
    """The shipped file of ``name`` switched to mTLS as docs/security.md says: usrpwd
    off, certificates in transport/link/tls, tls/ the only protocol."""
    cfg = zenoh.Config.from_file(shipped(name))
    own = certs / ca / (cert_name or name)
    cfg.insert_json5(
        "transport/auth/usrpwd",
        json.dumps({"user": None, "password": None, "dictionary_file": None}),
    )
    cfg.insert_json5(
        "transport/link/tls",
        json.dumps(
            {
                "root_ca_certificate": str(certs / "good" / "ca.pem"),
                "listen_certificate": f"{own}.pem",
                "listen_private_key": f"{own}.key",
                "connect_certificate": f"{own}.pem",
                "connect_private_key": f"{own}.key",
                "enable_mtls": True,
            }
        ),
    )
    cfg.insert_json5("transport/link/protocols", '["tls"]')
    cfg.insert_json5("listen/endpoints", json.dumps(listen or []))
    cfg.insert_json5("connect/endpoints", json.dumps(connect or []))
    return cfg


def test_mtls_common_names_drive_the_acl(certs: Path) -> None:
    hal_end = f"tls/127.0.0.1:{free_port()}"
    got: Counter[tuple[str, bytes]] = Counter()
    lock = threading.Lock()

    def on_sample(s: zenoh.Sample) -> None:
        with lock:
            got[(str(s.key_expr), s.payload.to_bytes())] += 1

    sessions: list[zenoh.Session] = []
    try:
        hal = zenoh.open(tls_config("hal", certs, listen=[hal_end]))
        sessions.append(hal)
        hal.declare_subscriber("strata/r0/**", on_sample)
        good = {
            n: zenoh.open(tls_config(n, certs, connect=[hal_end])) for n in ("controller", "vision")
        }
        sessions += good.values()
        assert wait_until(lambda: len(list(hal.info.peers_zid())) == 2)
        rogue = zenoh.open(tls_config("controller", certs, connect=[hal_end], ca="rogue"))
        sessions.append(rogue)
        cmd = m.key("r0", "wheels/command")
        goal = m.key("r0", "vision/goal")
        for name, s in (("rogue", rogue), *good.items()):
            for _ in range(5):
                s.put(cmd, name.encode())
                # the shipped hal caps one link at 2000 commands/s; under load puts 2 ms
                # apart can leave in one batch and arrive together (seen at load 9)
                time.sleep(0.02)
            s.put(goal, name.encode())
        assert wait_until(lambda: got[(cmd, b"controller")] == 5 and got[(goal, b"vision")] == 1)
        time.sleep(0.3)  # the rogue's puts, had it a link, would be in by now
        assert got == {(cmd, b"controller"): 5, (goal, b"vision"): 1}
        assert list(rogue.info.peers_zid()) == []
        assert len(list(hal.info.peers_zid())) == 2
    finally:
        for s in reversed(sessions):
            s.close()


def test_describe_reads_the_certificate_common_name(certs: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "controller-mtls.json5"
    cfg.write_text(
        json.dumps(
            {
                "transport": {
                    "link": {
                        "tls": {
                            "root_ca_certificate": str(certs / "good" / "ca.pem"),
                            "connect_certificate": str(certs / "good" / "controller.pem"),
                            "connect_private_key": str(certs / "good" / "controller.key"),
                            "enable_mtls": True,
                        }
                    }
                }
            }
        )
    )
    ident = describe(str(cfg))
    assert (ident.user, ident.cert_common_name, ident.mtls) == (None, "strata-controller", True)
    assert may_put(shipped("hal"), ident) == ["strata/*/wheels/command", "strata/*/learner/**"]
