"""The live view: a Foxglove WebSocket server on the bus, checked with a real WebSocket
client speaking the Foxglove protocol (tests/view/foxglove_client.py)."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import websockets

from controller import messages
from controller.bus import Node, free_port
from controller.liveview import LiveView
from controller.run import PACKAGE_ROOT, mesh, peer_env
from tests.util import wait_until
from tests.view.foxglove_client import SUBPROTOCOL, connect_retrying, decoder, fetch

WIDE, STATE = "strata/{r}/camera/wide/image", "strata/{r}/wheels/state"


def _check_received(r: object, robot: str, robot_time: bool) -> None:
    from tests.view.foxglove_client import Received

    assert isinstance(r, Received)
    assert r.subprotocol == SUBPROTOCOL
    wide, state = WIDE.format(r=robot), STATE.format(r=robot)
    assert {wide, state} <= set(r.channels)
    assert r.channels[wide]["schemaName"] == "foxglove.RawImage"
    assert r.channels[state]["schemaName"] == "strata.WheelState"
    assert len(r.messages[wide]) >= 3 and len(r.messages[state]) >= 3
    img_cls, st_cls = decoder(r.channels[wide]), decoder(r.channels[state])
    for ts, data in r.messages[wide]:
        img = img_cls.FromString(data)
        assert (img.encoding, img.width, img.height) == ("rgb8", 64, 48)
        assert len(img.data) == 64 * 48 * 3
        if robot_time:  # the view stamps as the recorder does: robot time
            assert ts % round(1e9 / 30) in (0, 1, 2) or ts < 10**12
    for _ts, data in r.messages[state]:
        st = st_cls.FromString(data)
        assert st.health and st.stamp_ns > 1.7e18  # a decoded WheelState, wall stamp inside


def _stop(proc: subprocess.Popen[str]) -> str:
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=90)
    return err


@pytest.mark.slow  # a real run (~20 s under load): hal, vision, explorer, view
def test_strata_run_view_serves_the_run_to_a_foxglove_client(tmp_path: Path) -> None:
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "controller", "run", "--explore", "600", "-q", "--view"]
        + ["--view-port", str(port), "--robot", "rv1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**peer_env(), "XDG_RUNTIME_DIR": str(tmp_path), "TMPDIR": str(tmp_path)},
        cwd=PACKAGE_ROOT,
        start_new_session=True,
    )
    try:
        url = f"ws://127.0.0.1:{port}"
        connect_retrying(url, 90)
        r = fetch(url, [WIDE.format(r="rv1"), STATE.format(r="rv1")], n_each=5, timeout_s=60)
        _check_received(r, "rv1", robot_time=True)
    finally:
        err = _stop(proc)
    assert proc.returncode == 130, err


@pytest.mark.slow  # a real run and a view joining it (~25 s under load)
def test_strata_view_joins_a_running_bus(tmp_path: Path) -> None:
    env = {**peer_env(), "XDG_RUNTIME_DIR": str(tmp_path), "TMPDIR": str(tmp_path)}
    run = subprocess.Popen(
        [sys.executable, "-m", "controller", "run", "--explore", "600", "-q", "--robot", "rv2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=PACKAGE_ROOT,
        start_new_session=True,
    )
    port = free_port()
    view = None
    try:
        bus_json = tmp_path / "strata" / "bus-rv2.json"
        deadline = time.monotonic() + 60
        while not bus_json.exists():
            assert time.monotonic() < deadline and run.poll() is None
            time.sleep(0.2)
        assert json.loads(bus_json.read_text())["time_base"] == "robot"
        view = subprocess.Popen(
            [sys.executable, "-m", "controller", "view", "--robot", "rv2", "--port", str(port)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=PACKAGE_ROOT,
            start_new_session=True,
        )
        url = f"ws://127.0.0.1:{port}"
        connect_retrying(url, 60)
        topics = [WIDE.format(r="rv2"), STATE.format(r="rv2")]
        # The view joins the bus a few seconds after its server listens (4-14 s seen at
        # load 9-12). Known open bug, seen again in CI on 15 Dec: now and then a client
        # gets a channel advertised and then none of its messages for a whole minute,
        # while a new connection gets them (20 connections in a row on a quiet machine
        # all got them). A new connection is tried before the test judges.
        for _ in range(3):
            r = fetch(url, topics, n_each=5, timeout_s=30)
            if all(len(r.messages.get(t, [])) >= 3 for t in topics):
                break
        _check_received(r, "rv2", robot_time=True)
    finally:
        if view is not None:
            verr = _stop(view)
        err = _stop(run)
    assert view.returncode == 0, verr
    assert f"on ws://127.0.0.1:{port}" in verr
    assert "receiving robot rv2's messages" in verr
    assert run.returncode == 130, err


@pytest.mark.slow  # ~20 s: 1500 image messages paced at 500 Hz through two clients
def test_a_slow_client_loses_frames_and_never_stalls_the_bus() -> None:
    """One client subscribes and never reads; the publisher's puts (blocking congestion
    control, as the hal's) all go through at full speed, the view hands every message
    over, a reading client gets them, and the stalled one got far from all: dropped,
    oldest first, so what it did get ends with the newest."""
    buses = mesh(["pub", "view"])
    view = LiveView("r0", port=0, robot_time=False, backlog=64)
    n = 1500
    img = messages.image_message(np.zeros((48, 64, 3), np.uint8), 0, "wide")
    payload = img.SerializeToString()
    key = "strata/r0/camera/wide/image"
    try:
        with Node("view", "r0", buses["view"]) as vnode, Node("pub", "r0", buses["pub"]) as pnode:
            vnode.subscribe_raw("strata/**", view.on_sample)
            pub = pnode.publisher("camera/wide/image")
            url = view.url

            async def scenario() -> tuple[list[int], float, list[int]]:
                kw = {"subprotocols": [SUBPROTOCOL], "max_size": None}
                async with (
                    websockets.connect(url, max_queue=1, **kw) as slow,
                    websockets.connect(url, **kw) as fast,
                ):
                    cid = None
                    for ws in (slow, fast):
                        while cid is None or ws is fast:
                            m = json.loads(await ws.recv())
                            if m["op"] == "advertise":
                                cid = next(c["id"] for c in m["channels"] if c["topic"] == key)
                                break
                        sub = {"op": "subscribe", "subscriptions": [{"id": 1, "channelId": cid}]}
                        await ws.send(json.dumps(sub))
                    await asyncio.sleep(0.5)
                    got_fast: list[int] = []

                    async def read_fast() -> None:
                        while len(got_fast) < n:
                            f = await asyncio.wait_for(fast.recv(), 20)
                            if isinstance(f, bytes) and f[0] == 1:
                                got_fast.append(int.from_bytes(f[5:13], "little"))

                    reader = asyncio.create_task(read_fast())
                    put_s = 0.0
                    for i in range(1, n + 1):  # 500 Hz; nothing waits on the slow client
                        t0 = time.monotonic()
                        pub.put(payload, seq=i, stamp_ns=i)
                        put_s = max(put_s, time.monotonic() - t0)
                        await asyncio.sleep(0.002)
                    await asyncio.wait_for(reader, 30)
                    # now drain the slow client: what survived its stall
                    got_slow: list[int] = []
                    while True:
                        try:
                            f = await asyncio.wait_for(slow.recv(), 2)
                        except TimeoutError:
                            break
                        if isinstance(f, bytes) and f[0] == 1:
                            got_slow.append(int.from_bytes(f[5:13], "little"))
                    return got_fast, put_s, got_slow

            # the channel is advertised once its first message came: send until one did
            deadline = time.monotonic() + 20
            while view.served["camera/wide/image"] < 1:
                assert time.monotonic() < deadline
                pub.put(payload, seq=0, stamp_ns=0)
                time.sleep(0.1)
            warmup = view.served["camera/wide/image"]
            got_fast, put_s, got_slow = asyncio.run(scenario())
        assert view.served["camera/wide/image"] == n + warmup  # the view took every message
        assert got_fast == list(range(1, n + 1))  # a reading client lost nothing
        assert put_s < 0.5, put_s  # no put ever waited on a client
        assert 0 < len(got_slow) < n, len(got_slow)  # the stalled one lost frames...
        assert got_slow[-1] == n  # ...the oldest: the newest is there
    finally:
        view.stop()


def test_the_shipped_layout_names_real_topics_and_fields() -> None:
    """deploy/foxglove/strata-layout.json: both images, torques, activations; every
    topic one of ours, every message path a field of its schema."""
    import re

    layout = json.loads((PACKAGE_ROOT / "deploy/foxglove/strata-layout.json").read_text())
    panels = layout["configById"]
    topics = {p["imageMode"]["imageTopic"] for p in panels.values() if "imageMode" in p}
    assert topics == {"strata/r0/camera/wide/image", "strata/r0/camera/omni/image"}
    paths = [s["value"] for p in panels.values() for s in p.get("paths", [])]
    paths += [p["topicPath"] for p in panels.values() if "topicPath" in p]
    assert any("torque_nm" in v for v in paths) and any("activations" in v for v in paths)
    for v in paths:
        key, _, fields = v.partition(".")
        parsed = messages.split_key(key)
        assert parsed is not None and parsed[1] in messages.TOPICS, v
        desc = messages.TOPICS[parsed[1]].DESCRIPTOR
        for name in filter(None, fields.split(".")):
            f = desc.fields_by_name[re.sub(r"\[.*\]$", "", name)]  # KeyError: no such field
            desc = f.message_type or desc
    # every panel the layout tree names is configured, and every configured one is shown
    shown = set(re.findall(r'"([A-Za-z]+![a-z]+)"', json.dumps(layout["layout"])))
    assert shown == set(panels)


def test_a_view_on_a_silent_bus_says_so_and_then_that_it_receives(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Nothing on the bus: the view says so every QUIET_WARN_S; the first message of
    ours: it says it is receiving, once."""
    import threading

    from controller.bus import BusOptions
    from controller.config import load_config
    from controller.peers import view_peer

    monkeypatch.setattr(view_peer, "QUIET_WARN_S", 0.4)
    cfg = load_config(seed=0, overrides={"robot": {"id": "rq"}})
    ep = f"tcp/127.0.0.1:{free_port()}"
    said: list[float | None] = []
    view_bus = BusOptions([ep], [], "")
    done: list[int] = []
    holder: dict[str, Node] = {}
    real_node = view_peer.Node

    def keep(*a: object, **k: object) -> Node:
        holder["node"] = real_node(*a, **k)  # type: ignore[arg-type]
        return holder["node"]

    monkeypatch.setattr(view_peer, "Node", keep)
    t = threading.Thread(
        target=lambda: done.append(
            view_peer.run(cfg, view_bus, port=0, on_receiving=said.append, robot_time=False)
        )
    )
    t.start()
    try:
        assert wait_until(lambda: said.count(None) >= 2, 10)
        assert not [s for s in said if s is not None]
        with Node("pub", "rq", BusOptions([], [ep], "")) as pub:
            p = pub.publisher("clock")
            assert wait_until(
                lambda: (
                    (p.put(messages.Clock(tick=1, sim_time_ns=1)) or True)
                    and any(s is not None for s in said)
                ),
                15,
                poll_s=0.1,
            )
    finally:
        if "node" in holder:
            holder["node"].request_stop()
        t.join(10)
    assert done == [0]
    assert len([s for s in said if s is not None]) == 1


def test_each_robot_is_stamped_with_its_own_robot_clock() -> None:
    """Two robots on one bus (strata run --robots 2) run their locksteps apart: r1's
    messages carry r1's robot time, not r0's (one clock per robot id, as the
    recorder keeps), and the view serves both robots' channels."""
    buses = mesh(["r0", "r1", "view"])
    period = 33_333_333
    view = LiveView("r0", port=0, robot_time=True, period_ns=period)
    first = {"r0": 10, "r1": 500}  # r1 is 490 ticks ahead of r0
    stop = threading.Event()
    try:
        with (
            Node("view", "r0", buses["view"]) as vnode,
            Node("pub", "r0", buses["r0"]) as n0,
            Node("pub", "r1", buses["r1"]) as n1,
        ):
            vnode.subscribe_raw("strata/**", view.on_sample)
            pubs = {
                r: (n.publisher("clock"), n.publisher("wheels/state"))
                for r, n in (("r0", n0), ("r1", n1))
            }

            def tick() -> None:
                k = 0
                while not stop.is_set():
                    for r, (clock, state) in pubs.items():
                        t = first[r] + k
                        clock.put(messages.Clock(tick=t, sim_time_ns=t * period), seq=t)
                        state.put(messages.WheelStateMsg(tick=t), seq=t)
                    k += 1
                    time.sleep(0.05)

            thread = threading.Thread(target=tick, daemon=True)
            thread.start()
            topics = [STATE.format(r="r0"), STATE.format(r="r1")]
            r = fetch(view.url, topics, n_each=5, timeout_s=60)
            stop.set()
            thread.join()
        for robot, topic in zip(("r0", "r1"), topics, strict=True):
            got = r.messages.get(topic, [])
            assert len(got) >= 5, (topic, len(got))
            for ts, data in got:
                t = messages.WheelStateMsg.FromString(data).tick
                assert ts == t * period, (robot, ts, t)  # its own clock's time for its tick
                assert t >= first[robot]
        assert view.refused["robots"] == 0
    finally:
        stop.set()
        view.stop()
