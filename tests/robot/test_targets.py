"""Saved targets: the steadiness judgement, the targets file, and ``strata target``
against a real Zenoh peer publishing vision (no vision, goal not seen, not steady,
a good recording the task reads back)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from controller import messages
from controller.bus import BusOptions, Node, free_port, loopback_endpoint
from controller.run import PACKAGE_ROOT, peer_env
from controller.targets import MIN_FRAMES, TargetError, TargetStore, steady_target
from controller.task import Features, load_targets
from hal.errors import ConfigError


def _frames(n: int, wide=None, omni=(0.4, 0.6), jitter: float = 0.0) -> list[Features]:
    out = []
    for k in range(n):
        d = jitter * (k % 2)
        out.append(Features(wide, None if omni is None else (omni[0] + d, omni[1] - d)))
    return out


def test_a_steady_reading_gives_its_median_and_figures() -> None:
    frames = _frames(9, wide=(0.5, 0.3), omni=(0.4, 0.6), jitter=0.01)
    rec = steady_target("dock", frames, seconds=2.0, pose=(1.0, 2.0, 0.5))
    assert rec.target.features.wide == (0.5, 0.3)
    assert rec.target.features.omni == (0.4, 0.6)  # 4 of 9 jittered: the median is the rest
    assert rec.frames == 9 and rec.spread == pytest.approx({"wide": 0.0, "omni": 0.01})
    d = rec.to_dict()
    assert d["pose"] == (1.0, 2.0, 0.5) and d["recorded"]["frames"] == 9


@pytest.mark.parametrize(
    ("frames", "match"),
    [
        (_frames(MIN_FRAMES - 1), "only 4 vision frames"),
        (_frames(10, omni=None), "goal not seen"),
        (_frames(10, jitter=0.05), "not steady: the goal's centroid in the omni camera moved"),
        (
            _frames(6, wide=(0.5, 0.5)) + _frames(4, wide=None),
            "not steady: the wide camera saw the goal in 6 of 10",
        ),
    ],
)
def test_a_reading_that_cannot_be_a_target_says_why_in_one_line(frames, match) -> None:
    with pytest.raises(TargetError, match=match) as exc:
        steady_target("dock", frames, seconds=2.0)
    assert "\n" not in str(exc.value)


def test_the_store_adds_replaces_lists_and_deletes_and_the_task_reads_it(tmp_path) -> None:
    store = TargetStore(tmp_path / "sub" / "t.json")
    assert store.records() == []
    a = steady_target("a", _frames(6), seconds=1.0).to_dict()
    b = steady_target("b", _frames(6, omni=(0.2, 0.2)), seconds=1.0).to_dict()
    store.add(a)
    store.add(b)
    with pytest.raises(TargetError, match="already in .*--replace"):
        store.add(a)
    store.add(steady_target("a", _frames(6, omni=(0.3, 0.3)), seconds=1.0).to_dict(), replace=True)
    targets = {t.name: t for t in load_targets(store.path)}  # the learner's own reader
    assert targets["a"].features.omni == (0.3, 0.3) and targets["b"].features.omni == (0.2, 0.2)
    store.delete("b")
    assert [t.name for t in store.targets()] == ["a"]
    with pytest.raises(TargetError, match="no target 'b' .* known: a"):
        store.delete("b")
    assert [p.name for p in store.path.parent.iterdir()] == ["t.json"]  # no temporary left
    store.path.write_text("{not json")
    with pytest.raises(TargetError, match="cannot read targets"):
        store.records()
    with pytest.raises(ConfigError, match="bad target name"):
        steady_target("-x", _frames(6), seconds=1.0)


def _cli(*args: str, xdg: Path, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    env = peer_env()
    env["XDG_DATA_HOME"] = str(xdg)
    return subprocess.run(
        [sys.executable, "-m", "controller", "target", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=PACKAGE_ROOT,
    )


def _one_line_error(r: subprocess.CompletedProcess[str], match: str) -> None:
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("strata ") and ": error:" in ln]
    assert len(lines) == 1 and match in lines[0], r.stderr
    assert "Traceback" not in r.stderr


class FakeVision:
    """A real Zenoh peer publishing ``vision/goal`` at ~30 Hz with what ``views(k)`` says."""

    def __init__(self) -> None:
        self.endpoint = loopback_endpoint(free_port())
        self.node = Node("vision", "r0", BusOptions([self.endpoint], []))
        self.views = lambda k: ((0.5, 0.3), (0.4, 0.6))
        self.publishing = threading.Event()
        self.stop = threading.Event()

    def run(self) -> None:
        pub = self.node.publisher("vision/goal")
        k = 0
        while not self.stop.wait(1 / 30):
            if not self.publishing.is_set():
                continue
            msg = messages.VisionGoal(tick=k, stamp_ns=time.time_ns())
            for name, uv in zip(("goal_wide", "goal_omni"), self.views(k), strict=True):
                blob = getattr(msg, name)
                blob.visible = uv is not None
                if uv is not None:
                    blob.u, blob.v, blob.area_px = uv[0], uv[1], 100.0
            pub.put(msg, seq=k)
            k += 1


@pytest.fixture
def vision() -> Iterator[FakeVision]:
    fv = FakeVision()
    with fv.node:
        t = threading.Thread(target=fv.run, daemon=True)
        t.start()
        yield fv
        fv.stop.set()
        t.join(2)


@pytest.mark.slow  # eleven CLI runs, each a fresh interpreter and Zenoh session (~2-4 s)
def test_record_on_the_bus_no_vision_goal_not_seen_not_steady_then_saved(
    vision: FakeVision, tmp_path: Path
) -> None:
    rec = ("record", "dock", "--connect", vision.endpoint, "--seconds", "1", "--wait", "1.5")
    _one_line_error(_cli(*rec, xdg=tmp_path), "no vision on the bus: nothing on strata/r0/vision")
    vision.publishing.set()
    vision.views = lambda k: (None, None)
    _one_line_error(_cli(*rec, xdg=tmp_path), "goal not seen")
    vision.views = lambda k: ((0.5, 0.3), (0.4 + 0.01 * (k % 20), 0.6))
    _one_line_error(_cli(*rec, xdg=tmp_path), "not steady: the goal's centroid in the omni")
    vision.views = lambda k: ((0.5, 0.3), (0.4, 0.6))
    r = _cli(*rec, xdg=tmp_path)
    assert r.returncode == 0, r.stderr
    path = tmp_path / "strata" / "targets-r0.json"  # the documented default place
    assert r.stdout.strip() == str(path)
    (t,) = load_targets(path)
    assert t.name == "dock" and t.features == Features(
        (0.5, 0.3), (0.4, 0.6), 100.0
    )  # the omni area kept
    _one_line_error(_cli(*rec, xdg=tmp_path), "already in")
    assert _cli(*rec, "--replace", xdg=tmp_path).returncode == 0

    r = _cli("list", xdg=tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("dock\twide u 0.500 v 0.300, omni u 0.400")
    r = _cli("show", "dock", xdg=tmp_path)
    assert r.returncode == 0 and json.loads(r.stdout)["recorded"]["frames"] >= 20
    _one_line_error(_cli("show", "nope", xdg=tmp_path), "no target 'nope'")
    assert _cli("delete", "dock", xdg=tmp_path).returncode == 0
    assert load_targets(path) == []
    _one_line_error(_cli("delete", "dock", xdg=tmp_path), "known: none")


def test_run_with_the_learner_needs_a_hierarchy(tmp_path: Path) -> None:
    for flags in (("--task", "dock"), ("--level", "1")):
        r = subprocess.run(
            [sys.executable, "-m", "controller", "run", *flags],
            capture_output=True,
            text=True,
            timeout=60,
            env=peer_env(),
            cwd=PACKAGE_ROOT,
        )
        _one_line_error(r, "need --hierarchy FILE.npz")
