"""``strata log replay``: a real run's log put back on real Zenoh (loopback).

The acceptance test: the run's two camera topics replayed into a freshly started vision
peer (its own process, the run's config from the log) give, tick for tick, the very
vision/goal messages of the original run, as recorded by a recorder peer listening to
the replay.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from controller import messages
from controller.bus import BusOptions, Node
from controller.mcaplog.errors import LogFormatError, LogTruncatedError, ReplayError
from controller.mcaplog.reader import iter_raw, run_metadata
from controller.mcaplog.replay import replay, select_topics
from controller.run import PACKAGE_ROOT, mesh, peer_env, spawn_peer, stop_peer
from tests.mcaplog.conftest import RUN_TICKS

IMAGE_TOPICS = ["camera/wide/image", "camera/omni/image"]
BLOBS = ("goal_wide", "goal_omni", "ball_wide", "ball_omni")


def vision_rows(path: Path) -> list[tuple[Any, ...]]:
    """Every vision/goal message of a log as (tick, then visible, u, v, area of each blob),
    process_ms left out (it is a wall-clock measurement), in log order."""
    rows = []
    for m in iter_raw(path):
        parsed = messages.split_key(m.topic)
        if parsed is None or parsed[1] != "vision/goal":
            continue
        g = messages.decode("vision/goal", m.data)
        row: list[Any] = [int(g.tick)]
        for b in BLOBS:
            blob = getattr(g, b)
            row += [blob.visible, blob.u, blob.v, blob.area_px]
        rows.append(tuple(row))
    return rows


def test_replayed_images_into_a_fresh_vision_peer_give_the_same_goals(
    run_log: Path, tmp_path: Path
) -> None:
    original = vision_rows(run_log)
    assert [r[0] for r in original] == list(range(RUN_TICKS))
    # the run saw the goal now and then: the comparison is not only of empty blobs
    assert sum(r[1] for r in original) + sum(r[5] for r in original) > RUN_TICKS // 4

    cfg = run_metadata(run_log)["config"]
    run_config = tmp_path / "run-config.json"
    run_config.write_text(json.dumps(cfg))  # the plain dict the log recorded
    buses = mesh(["vision", "recorder", "replay", "watch"])
    out = tmp_path / "replayed.mcap"
    peers = [
        spawn_peer("vision", run_config, buses["vision"], tmp_path / "vision.log"),
        spawn_peer(
            "recorder",
            run_config,
            buses["recorder"],
            tmp_path / "recorder.log",
            ["--out", str(out)],
        ),
    ]
    seen: list[int] = []
    try:
        with Node("watch", cfg["robot"]["id"], buses["watch"]) as watch:
            watch.subscribe("vision/goal", lambda msg, seq, stamp: seen.append(int(msg.tick)))
            missing = watch.wait_for_peers(["vision", "recorder"], timeout_s=30)
            assert not missing, (missing, [p.tail() for p in peers])
            time.sleep(0.5)  # the recorder's subscription reaches the vision peer's session too
            # at the recorded pace: see replay.py on --fast and the vision peer's pairing
            report = replay(run_log, buses["replay"], rate=1.0, topics=IMAGE_TOPICS, wait_s=10)
            assert report.unmatched == []
            assert report.sent == {
                messages.key(cfg["robot"]["id"], t): RUN_TICKS for t in IMAGE_TOPICS
            }
            deadline = time.monotonic() + 30
            while len(seen) < RUN_TICKS and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.3)  # anything extra (a duplicate) would show up now
    finally:
        codes = [stop_peer(p) for p in peers]
    assert codes == [0, 0], [p.tail() for p in peers]
    assert sorted(seen) == list(range(RUN_TICKS))

    replayed = vision_rows(out)
    assert len(replayed) == RUN_TICKS
    by_tick = {r[0]: r for r in replayed}
    assert len(by_tick) == RUN_TICKS, "duplicate ticks in the replayed vision output"
    for row in original:
        assert by_tick[row[0]] == row, (row, by_tick[row[0]])


@contextlib.contextmanager
def listening(
    slow_s: float = 0.0,
) -> Iterator[tuple[BusOptions, list[tuple[str, bytes, bytes | None, float]]]]:
    """A session on a free loopback port recording every sample on strata/** as (key,
    payload, attachment, arrival monotonic time); ``slow_s`` per sample makes it a slow
    subscriber. Yields the replay side's BusOptions and the list."""
    nets = mesh(["listen", "replay"])
    got: list[tuple[str, bytes, bytes | None, float]] = []
    lock = threading.Lock()
    node = Node("listen", "r0", nets["listen"])
    node.open()

    def on_sample(s: Any) -> None:
        att = s.attachment
        with lock:
            got.append(
                (
                    str(s.key_expr),
                    s.payload.to_bytes(),
                    None if att is None else att.to_bytes(),
                    time.monotonic(),
                )
            )
        if slow_s:
            time.sleep(slow_s)

    # one wildcard subscription: one callback queue, so arrival order is send order
    node.subscribe_raw("strata/**", on_sample)
    try:
        yield nets["replay"], got
    finally:
        node.close()


@pytest.fixture
def listener() -> Iterator[tuple[BusOptions, list[tuple[str, bytes, bytes | None, float]]]]:
    with listening() as x:
        yield x


def test_fast_replay_to_a_slow_subscriber_loses_nothing(run_log: Path) -> None:
    keys = [messages.key("r0", t) for t in IMAGE_TOPICS]
    expected = [
        (m.topic, m.data, messages.pack_envelope(m.sequence, m.publish_time_ns))
        for m in iter_raw(run_log, keys)
    ]
    with listening(slow_s=0.002) as (bus, got):  # ~1 s of work for the 480 frames
        report = replay(run_log, bus, fast=True, topics=IMAGE_TOPICS, wait_s=10, linger_s=2.0)
        assert report.rate is None and report.messages == 2 * RUN_TICKS
    assert [(k, p, a) for k, p, a, _ in got] == expected


def test_replay_keeps_keys_bytes_and_envelopes_and_scales_timing(
    run_log: Path, listener: Any
) -> None:
    bus, got = listener
    topics = ["clock", "strata/r0/wheels/command"]
    expected = [
        (m.topic, m.data, messages.pack_envelope(m.sequence, m.publish_time_ns), m.log_time_ns)
        for m in iter_raw(run_log, ["strata/r0/clock", "strata/r0/wheels/command"])
    ]
    assert len(expected) == 2 * RUN_TICKS
    span_s = (expected[-1][3] - expected[0][3]) / 1e9
    rate = 4.0
    report = replay(run_log, bus, rate=rate, topics=topics, wait_s=10, linger_s=0.3)
    assert report.messages == len(expected) and not report.stopped
    assert report.log_span_s == pytest.approx(span_s)
    # the schedule is the log's spacing over the rate: never earlier; later only by the
    # lateness the report admits (a loaded machine), and that stays well under a second
    assert report.wall_s >= span_s / rate * 0.98, (report.wall_s, span_s)
    assert report.wall_s <= span_s / rate + report.max_late_s + 0.05, (
        report.wall_s,
        report.max_late_s,
    )
    assert report.max_late_s < 1.0
    assert [(k, p, a) for k, p, a, _ in got] == [(k, p, a) for k, p, a, _ in expected]
    # the sequence carried is the tick (lockstep publishers), so peers pair by it
    assert [messages.unpack_envelope(a)[0] for k, _, a, _ in got if k.endswith("/clock")] == list(
        range(RUN_TICKS)
    )
    arrival_span = got[-1][3] - got[0][3]
    assert arrival_span >= span_s / rate * 0.7, (arrival_span, span_s / rate)


def test_topic_selection_and_errors(run_log: Path, tmp_path: Path) -> None:
    keys = ["strata/r0/clock", "strata/r0/camera/wide/image", "strata/r1/clock", "other/x"]
    assert select_topics(keys, None) == sorted(keys)
    assert select_topics(keys, ["clock"]) == ["strata/r0/clock", "strata/r1/clock"]
    assert select_topics(keys, "clock") == ["strata/r0/clock", "strata/r1/clock"]
    assert select_topics(keys, ["strata/r1/clock", "other/x"]) == ["strata/r1/clock", "other/x"]
    with pytest.raises(ReplayError, match="'camera/omni/image' is not in the log"):
        select_topics(keys, ["camera/omni/image"])
    bus = BusOptions([], [])
    with pytest.raises(ReplayError, match="rate"):
        replay(run_log, bus, rate=0.0)
    with pytest.raises(ReplayError, match="not in the log"):
        replay(run_log, bus, topics=["learner/events"])
    short = tmp_path / "killed.mcap"
    short.write_bytes(run_log.read_bytes()[: run_log.stat().st_size // 2])
    with pytest.raises(LogTruncatedError, match="recover"):
        replay(short, bus)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(LogFormatError):
        replay(junk, bus)


def test_cli_replay_says_what_it_did_and_refuses_without_a_bus(
    run_log: Path, listener: Any
) -> None:
    bus, got = listener
    cmd = [
        sys.executable,
        "-m",
        "controller",
        "log",
        "replay",
        str(run_log),
        "--fast",
        "--topics",
        "sim/pose",
        "--connect",
        bus.connect[0],
        "--listen",
        bus.listen[0],
        "-q",
    ]
    res = subprocess.run(
        cmd, capture_output=True, text=True, env=peer_env(), cwd=PACKAGE_ROOT, timeout=60
    )
    assert res.returncode == 0, res.stderr
    assert f"replayed {RUN_TICKS} messages on 1 topics" in res.stdout
    assert f"strata/r0/sim/pose: {RUN_TICKS}" in res.stdout
    assert len([g for g in got if g[0] == "strata/r0/sim/pose"]) == RUN_TICKS

    nowhere = subprocess.run(
        [sys.executable, "-m", "controller", "log", "replay", str(run_log)],
        capture_output=True,
        text=True,
        env={**peer_env(), "STRATA_CONNECT": ""},
        cwd=PACKAGE_ROOT,
        timeout=60,
    )
    assert nowhere.returncode == 2  # usage: nowhere to publish
    assert "--connect" in nowhere.stderr and "Traceback" not in nowhere.stderr
