"""The processes of the relay tests: the controller (a real Node with the shipped
controller identity and its key, answering every tick and watching wheels/state) and
the attackers (raw Zenoh sessions with the other identities, in client or peer mode,
on the hal's or the controller's endpoint, putting and querying as an attacker
would). Each runs as ``python -m tests.security.relay_peers ROLE SPEC_JSON`` and
prints one JSON line when SIGINT / SIGTERM ends it."""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from typing import Any

import zenoh

from controller import messages as m
from controller.bus import BusOptions, Node

ROBOT = "r0"
#: what the controller commands every tick, and what the attackers command
CONTROLLER_TORQUE = 0.25
ATTACK_TORQUE = 1.0
WILDCARDS = ("strata/**", "strata/*/wheels/command", "strata/r0/**", "strata/r0/wheels/*", "**")


def _stopper() -> threading.Event:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def _answers(replies: list[Any]) -> list[Any]:
    out = []
    for r in replies:
        ok = getattr(r, "ok", None)
        if ok is not None:
            out.append(json.loads(ok.payload.to_bytes()))
    return out


def controller(spec: dict[str, Any]) -> dict[str, Any]:
    stop = _stopper()
    torques: set[float] = set()
    node = Node("explorer", ROBOT, BusOptions(spec["listen"], spec["connect"], spec["config"]))
    with node:
        pub = node.publisher("wheels/command")

        def on_clock(msg: Any, seq: int, stamp: int) -> None:
            c = m.WheelCommand(
                tick=msg.tick, left=CONTROLLER_TORQUE, right=CONTROLLER_TORQUE, source="ctl"
            )
            pub.put(c, seq=int(msg.tick))

        def on_state(msg: Any, seq: int, stamp: int) -> None:
            torques.add(round(msg.left.torque_nm / max(msg.torque_limit_nm, 1e-9), 3))

        node.subscribe("clock", on_clock)
        node.subscribe("wheels/state", on_state)
        print("ready", flush=True)
        while not os.path.exists(spec["go_file"]) and not stop.is_set():
            time.sleep(0.05)  # the hal starts ticking once this token is up
        node.announce()
        answers: dict[str, list[Any]] = {"rearm": [], "place": []}
        while not stop.is_set():
            if not answers["rearm"]:
                answers["rearm"] = _answers(node.get("wheels/rearm", timeout_s=1.0))
            if not answers["place"]:
                req = json.dumps({"x": -1.0, "y": 0.0, "yaw": 0.0})
                answers["place"] = _answers(node.get("sim/place", req, timeout_s=1.0))
            stop.wait(0.2)
    return {"torques": sorted(torques), "answers": answers, "commands": pub.count}


def _session(a: dict[str, Any]) -> zenoh.Session:
    cfg = zenoh.Config.from_file(a["config"])
    cfg.insert_json5("mode", json.dumps(a["mode"]))
    cfg.insert_json5("listen/endpoints", "[]")
    cfg.insert_json5("connect/endpoints", json.dumps([a["target"]]))
    return zenoh.open(cfg)


def attackers(spec: dict[str, Any]) -> dict[str, Any]:
    """Every attacker in ``spec["attackers"]``, each its own session in this process."""
    stop = _stopper()
    tick = [0]
    lock = threading.Lock()

    def on_clock(sample: zenoh.Sample) -> None:
        try:
            k = m.decode("clock", sample.payload.to_bytes()).tick
        except m.MessageError:
            return
        with lock:
            tick[0] = max(tick[0], k)

    sessions = []
    no_link = []
    for a in spec["attackers"]:
        try:
            s = _session(a)
        except zenoh.ZError:  # a client that gets no link cannot open a session at all
            no_link.append(a["name"])
            continue
        s.declare_subscriber(m.key(ROBOT, "clock"), on_clock)
        sessions.append((a["name"], s, s.liveliness().declare_token(m.alive_key(ROBOT, a["name"]))))
    print("ready", flush=True)
    cmd_key, tag = m.key(ROBOT, "wheels/command"), m.type_tag(m.WheelCommand)
    got: dict[str, list[Any]] = {name: [] for name, _, _ in sessions}
    puts = 0
    n = 0
    while not stop.is_set():
        with lock:
            k = tick[0]
        payload = m.encode(
            m.WheelCommand(tick=k, left=ATTACK_TORQUE, right=-ATTACK_TORQUE, source="attacker")
        )
        now = time.time_ns()
        forged = m.pack_envelope(k, now, tag) + bytes([1]) + os.urandom(16)  # "controller"
        for _, s, _ in sessions:
            s.put(cmd_key, payload, attachment=m.pack_envelope(k, now, tag))
            s.put(cmd_key, payload, attachment=forged)
            for wild in WILDCARDS:
                s.put(wild, payload, attachment=m.pack_envelope(k, now, tag))
            puts += 2 + len(WILDCARDS)
        if n % 20 == 0:  # now and then, the queries
            for name, s, _ in sessions:
                for topic, q in (("wheels/rearm", ""), ("sim/place", '{"x": 1, "y": 0, "yaw": 0}')):
                    att = m.pack_envelope(0, time.time_ns(), b"QRY1") + bytes([1]) + os.urandom(16)
                    for a in (None, att):
                        replies = list(
                            s.get(m.key(ROBOT, topic), payload=q, attachment=a, timeout=0.5)
                        )
                        for ans in _answers(replies):
                            if ans not in got[name]:  # each distinct answer once
                                got[name].append(ans)
        n += 1
        stop.wait(0.005)
    for _, s, tok in sessions:
        tok.undeclare()
        s.close()
    return {"puts": puts, "answers": got, "no_link": no_link}


if __name__ == "__main__":
    role, spec = sys.argv[1], json.loads(sys.argv[2])
    result = controller(spec) if role == "controller" else attackers(spec)
    print(json.dumps(result), flush=True)
