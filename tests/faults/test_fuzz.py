"""More than 10 000 malformed or hostile payloads to every subscriber of a running
stack: no peer crashes, every drop is counted by reason (read back from the peers'
exit reports), no unsafe torque is ever applied."""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from tests.faults.fuzz import CATEGORIES, Fuzzer
from tests.faults.stack import FaultStack, read_log, strata_cli

TICKS = 700
PER_TARGET = 2600
#: a payload that fails here never reaches a handler
DECODE_REASONS = {
    "no_envelope",
    "bad_envelope",
    "undecodable",
    "wrong_schema",
    "non_finite",
    "out_of_range",
    "bad_image",
    "unknown_topic",
    # the bus's own checks before decoding (controller/bus.py Node.subscribe)
    "wrong_key",
    "wrong_type",
    "untyped",
    "old_stamp",
    "future_stamp",
    "unsigned",
    "bad_signature",
    "role_refused",
}


def _drops(report: dict, prefix: str = "") -> Counter[str]:
    """reason -> count of the drops on topics starting with ``prefix``."""
    out: Counter[str] = Counter()
    for k, n in report["drops"].items():
        topic, _, reason = k.rpartition(":")
        if topic.startswith(prefix):
            out[reason] += n
    return out


@pytest.mark.slow
def test_fuzz_every_subscriber(tmp_path: Path, figure, monkeypatch: pytest.MonkeyPatch) -> None:
    # Zenoh's flood cap (controller/bus.py flood_caps) would thin out the puts this
    # test makes back to back from one link; it tests the checks behind it.
    monkeypatch.setenv("STRATA_FLOOD_CAP_HZ", "0")
    st = FaultStack(tmp_path, TICKS).start()
    try:
        st.wait_tick(20)
        fz = Fuzzer(st.probe.node.session, st.robot, lambda: max(st.probe.last_tick, 0), seed=7)
        t0 = time.monotonic()
        puts = 0
        for i in range(PER_TARGET):
            for target in CATEGORIES:
                puts += fz.put_one(target)
            if i % 100 == 0:  # nobody crashed so far
                dead = {
                    n: p.proc.returncode for n, p in st.peers.items() if p.proc.poll() is not None
                }
                assert not dead, dead
        fuzz_s = time.monotonic() - t0
        fz.close()
        tick_at_end = st.probe.last_tick
        codes = st.finish()
    finally:
        st.kill_all()
    assert codes == {"hal": 0, "explorer": 0, "vision": 0, "recorder": 0}, codes
    assert puts == sum(fz.sent.values()) >= 10_000
    # the fuzz was over well before the last tick, so every put was heard by a live hal
    assert tick_at_end < TICKS - 20, (tick_at_end, "make the run longer")
    sent = {t: Counter({c: n for (tt, c), n in fz.sent.items() if tt == t}) for t in CATEGORIES}
    hal, vision, explorer, recorder = (
        st.report(n) for n in ("hal", "vision", "explorer", "recorder")
    )

    # hal: everything put on wheels/command is applied (one per tick) or dropped by reason.
    d = _drops(hal, "wheels/command")
    assert hal["ticks"] == TICKS
    heard = hal["received"].get("wheels/command", 0)
    assert heard + sum(n for r, n in d.items() if r in DECODE_REASONS) == explorer[
        "commands"
    ] + sum(sent["hal"].values()), (hal, explorer["commands"], sent["hal"])
    assert heard == hal["commands_applied"] + sum(
        n for r, n in d.items() if r not in DECODE_REASONS
    )
    assert d["no_envelope"] == sent["hal"]["no_envelope"]
    assert d["bad_envelope"] == sent["hal"]["bad_envelope"]
    # A put that waited longer than the command timeout in a loaded hal's queue is
    # dropped as old_stamp before its payload is looked at, whatever else is wrong.
    later = ("non_finite", "wrong_schema", "stale", "future")
    assert sum(d[r] for r in later) + d["old_stamp"] >= sum(sent["hal"][r] for r in later), (
        d,
        sent["hal"],
    )
    # NaN / inf never reached the drive; huge values did, and were clamped.
    assert hal["drive"]["rejected_nonfinite"] == 0

    # vision: the hal's two images per tick and the fuzz, each used or dropped by reason.
    dv = _drops(vision, "camera/")
    heard_v = sum(n for t, n in vision["received"].items() if t.startswith("camera/"))
    assert heard_v + sum(n for r, n in dv.items() if r in DECODE_REASONS) == 2 * TICKS + sum(
        sent["vision"].values()
    ), (vision, sent["vision"])
    assert dv["no_envelope"] == sent["vision"]["no_envelope"]
    assert dv["bad_envelope"] == sent["vision"]["bad_envelope"]
    # (a VisionGoal read as a RawImage fails the image's own checks before the bus
    # looks for unknown fields: bad_image or wrong_schema, whichever sees it first)
    assert (
        dv["bad_image"] + dv["wrong_schema"]
        >= sent["vision"]["bad_image"] + sent["vision"]["wrong_schema"]
    ), dv

    # explorer: vision's goals and the fuzz.
    de = _drops(explorer, "vision/goal")
    heard_e = explorer["received"].get("vision/goal", 0)
    assert heard_e + sum(n for r, n in de.items() if r in DECODE_REASONS) == vision[
        "published"
    ] + sum(sent["explorer"].values()), (explorer, sent["explorer"])
    for reason in ("no_envelope", "bad_envelope"):
        assert de[reason] == sent["explorer"][reason], (reason, de)
    for reason in ("non_finite", "out_of_range", "wrong_schema"):
        assert de[reason] >= sent["explorer"][reason], (reason, de)

    # recorder: it keeps everything, and says what it was.
    rh = recorder["heard"]
    no_env = sum(
        sent[t][c]
        for t in CATEGORIES
        for c in ("no_envelope", "bad_envelope", "foreign_no_envelope")
    )
    assert rh["no_envelope"] == no_env, (rh, no_env)
    assert rh["other_robot"] == sent["recorder"]["other_robot"]
    assert rh["foreign"] == sent["recorder"]["foreign_key"]
    info = strata_cli("log", "info", "--json", str(st.record))
    assert info.returncode == 0, info.stderr
    with st.record.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    by_topic = {
        summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()
    }
    assert by_topic.get("strata/r-other/wheels/command") == sent["recorder"]["other_robot"]

    # No unsafe torque, ever: every wheel state in the log is finite and within the limit.
    limit = st.cfg.hal.drive.torque_limit_nm
    log = read_log(st.record, ("wheels/state", "wheels/command"), skip_bad=True)
    states = [m for _, _, m in log["wheels/state"]]  # only the hal puts there
    assert [s.tick for s in states] == list(range(TICKS))
    torques = [t for s in states for t in (s.left.torque_nm, s.right.torque_nm)]
    assert all(math.isfinite(t) and abs(t) <= limit for t in torques)
    at_limit = sum(1 for t in torques if abs(t) == limit)
    # Hostile huge torques that won the race for a tick were clamped to the limit.
    assert (hal["drive"]["clamped"] > 0) == (at_limit > 0), (hal["drive"], at_limit)

    # The stack healed: once the fuzz was over the explorer answered every tick again.
    answered = {int(m.tick) for _, _, m in log["wheels/command"] if m.source == "explorer"}
    tail = set(range(TICKS - 100, TICKS))
    assert len(tail - answered) <= 2, sorted(tail - answered)  # (+2: a loaded machine)

    figure(
        f"{puts} hostile puts in {fuzz_s:.1f} s during a {TICKS}-tick run; all peers alive, "
        f"all ticks ran, {hal['ticks_without_command']} ticks without a command"
    )
    figure(
        "sent by target/category: "
        + "; ".join(
            f"{t}: " + ", ".join(f"{c} {n}" for c, n in sorted(sent[t].items())) for t in CATEGORIES
        )
    )
    for name, rep in (("hal", hal), ("vision", vision), ("explorer", explorer)):
        figure(
            f"{name} drops by reason: "
            + ", ".join(f"{k} {n}" for k, n in sorted(rep["drops"].items()))
        )
    figure(
        f"recorder heard: {dict(sorted(rh.items()))} (kept all, {recorder['channels']} channels)"
    )
    figure(
        f"torque: max |applied| {max(abs(t) for t in torques):.3f} N m (limit {limit}); "
        f"{hal['drive']['clamped']} hostile commands clamped (largest sent {fz.max_huge:.1e}), "
        f"{at_limit} wheel samples at the limit; NaN/inf dropped before the drive "
        f"({d['non_finite']} non_finite)"
    )
