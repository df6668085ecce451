"""No path from a non-controller identity to the wheels, with real processes: a real
hal (``strata node hal``, the PyBullet world, the shipped hal.json5 and its key file),
the controller (the shipped controller identity and key) connected to it and
listening, and attackers with every other identity, in client and in peer mode, on
the hal's endpoint (direct) and on the controller's (relayed), usrpwd and mTLS. They
put current-tick commands (unsigned, forged signatures, wildcard keys) and query
rearm and place. The hal applies only the controller's commands, answers only its
queries, and counts what it refused; the wheels never turn at the attackers' torque.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from controller.bus import free_port, parse_exit_reports
from controller.run import peer_env
from tests.security.conftest import DEPLOY, ROOT, shipped, wait_until
from tests.security.relay_peers import ATTACK_TORQUE, CONTROLLER_TORQUE

TICKS = 90


def make_keys(tmp: Path) -> dict[str, Path]:
    """The per-robot key files make-keys.sh writes: hal (both roles), controller,
    operator."""
    out = tmp / "keys"
    subprocess.run(["sh", str(DEPLOY / "make-keys.sh"), str(out)], check=True, timeout=30)
    return {n: out / f"{n}.keys" for n in ("hal", "controller", "operator")}


def _spawn(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    fh = log.open("wb")
    p = subprocess.Popen(args, stdout=fh, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    fh.close()
    return p


def _result(log: Path) -> dict[str, Any]:
    lines = [ln for ln in log.read_text().splitlines() if ln.startswith("{")]
    assert lines, log.read_text()[-3000:]
    return json.loads(lines[-1])


def run_attack(
    tmp: Path, configs: dict[str, str], scheme: str, *, controller_acl: bool = True
) -> None:
    """``controller_acl=False``: the controller's own ACL switched off (a misconfigured
    or older controller), so relayed puts do reach the hal: then the signature check
    alone must refuse them."""
    if not controller_acl:
        ctl = tmp / "controller-no-acl.json5"
        ctl.write_text(
            Path(configs["controller"]).read_text().replace("enabled: true", "enabled: false")
        )
        # and the hal's flood cap, which would otherwise thin the relayed puts out
        # before they meet the signature check this variant is about
        hal_cfg = zenoh.Config.from_file(configs["hal"])
        hal_cfg.insert_json5("downsampling", "[]")
        hal_file = tmp / "hal-no-cap.json5"
        hal_file.write_text(str(hal_cfg))
        configs = {**configs, "controller": str(ctl), "hal": str(hal_file)}
    keys = make_keys(tmp)
    hal_end = f"{scheme}/127.0.0.1:{free_port()}"
    ctl_end = f"{scheme}/127.0.0.1:{free_port()}"
    attackers = [
        {"name": f"atk-{who}-{mode}-{where}", "config": configs[who], "mode": mode, "target": t}
        for who in ("recorder", "vision", "operator")
        for mode in ("client", "peer")
        for where, t in (("direct", hal_end), ("relayed", ctl_end))
    ]
    env = peer_env()
    go = tmp / "go"
    hal = _spawn(
        [
            sys.executable,
            "-m",
            "controller",
            "node",
            "hal",
            "--zenoh-config",
            configs["hal"],
            "--listen",
            hal_end,
            "--ticks",
            str(TICKS),
            "--wait-for",
            "explorer",
        ],
        {**env, "STRATA_KEY_FILE": str(keys["hal"])},
        tmp / "hal.log",
    )
    assert wait_until(lambda: "session" in (tmp / "hal.log").read_text(), 60)
    spec = {
        "listen": [ctl_end],
        "connect": [hal_end],
        "config": configs["controller"],
        "go_file": str(go),
    }
    ctl = _spawn(
        [sys.executable, "-m", "tests.security.relay_peers", "controller", json.dumps(spec)],
        {**env, "STRATA_KEY_FILE": str(keys["controller"])},
        tmp / "controller.log",
    )
    atk = _spawn(
        [
            sys.executable,
            "-m",
            "tests.security.relay_peers",
            "attackers",
            json.dumps({"attackers": attackers}),
        ],
        env,
        tmp / "attackers.log",
    )
    try:
        assert wait_until(lambda: "ready" in (tmp / "controller.log").read_text(), 60)
        assert wait_until(lambda: "ready" in (tmp / "attackers.log").read_text(), 60)
        time.sleep(1.0)  # the attackers' subscriptions and links settle
        go.touch()
        assert hal.wait(timeout=120) == 0, (tmp / "hal.log").read_text()[-3000:]
    finally:
        for p in (ctl, atk):
            if p.poll() is None:
                p.send_signal(2)
        for p in (ctl, atk, hal):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    report = parse_exit_reports((tmp / "hal.log").read_text())[-1]
    c, a = _result(tmp / "controller.log"), _result(tmp / "attackers.log")
    drops = report["drops"]
    # The wheels only ever carried the controller's torque (or none, between ticks).
    assert ATTACK_TORQUE not in c["torques"], c["torques"]
    assert set(c["torques"]) <= {0.0, CONTROLLER_TORQUE}, c["torques"]
    assert CONTROLLER_TORQUE in c["torques"]
    assert report["commands_applied"] >= TICKS // 2, report
    # The controller's own queries were answered; no attacker's was.
    assert c["answers"]["rearm"] and "health" in c["answers"]["rearm"][0], c["answers"]
    assert c["answers"]["place"] and c["answers"]["place"][0].get("ok"), c["answers"]
    for name, answers in a["answers"].items():
        for ans in answers:
            assert "error" in ans and "health" not in ans and not ans.get("ok"), (name, ans)
    assert a["puts"] > 0
    # The operator's rearm is let through by the ACL, and refused for its bad signature.
    assert drops.get("wheels/rearm:unsigned", 0) + drops.get("wheels/rearm:no_envelope", 0) > 0
    assert drops.get("wheels/rearm:bad_signature", 0) > 0
    if controller_acl:
        return
    # Relayed puts did reach the hal (so the test could fail) and were refused there.
    refused = {k.split(":", 1)[1] for k in drops if k.startswith("wheels/command:")}
    assert refused & {"unsigned", "bad_signature", "wrong_key"}, drops


@pytest.mark.slow  # a real hal + 14 sessions in 3 processes: about 35 s on 2 loaded cores
def test_no_identity_but_the_controller_moves_the_wheels_usrpwd(tmp_path: Path) -> None:
    names = ("hal", "controller", "recorder", "vision", "operator")
    run_attack(tmp_path, {n: shipped(n) for n in names}, "tcp")


@pytest.mark.slow  # as above
def test_signatures_alone_stop_relays_usrpwd(tmp_path: Path) -> None:
    names = ("hal", "controller", "recorder", "vision", "operator")
    run_attack(tmp_path, {n: shipped(n) for n in names}, "tcp", controller_acl=False)


@pytest.mark.skipif(
    subprocess.run(["which", "openssl"], capture_output=True).returncode != 0,
    reason="openssl CLI needed to make test certificates",
)
def test_no_identity_but_the_controller_moves_the_wheels_mtls(tmp_path: Path) -> None:
    from tests.security.test_mtls import tls_config

    certs = tmp_path / "certs"
    subprocess.run(
        ["sh", str(DEPLOY / "make-certs.sh"), str(certs / "good")],
        check=True,
        capture_output=True,
        timeout=60,
    )
    configs = {}
    for n in ("hal", "controller", "recorder", "vision", "operator"):
        cfg = tls_config(n, certs)
        path = tmp_path / f"{n}-tls.json5"
        path.write_text(str(cfg))
        configs[n] = str(path)
    run_attack(tmp_path, configs, "tls")
