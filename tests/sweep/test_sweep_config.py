"""The sweep file and the command line: one line naming a bad key, an unreachable
scheduler, the plan and its cost (--dry-run); Wilson intervals."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from controller.commands import main
from controller.sweep.config import SweepConfig, load_sweep
from controller.sweep.report import wilson
from hal.errors import ConfigError
from tests.sweep.conftest import TINY, free_port

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("edit", "named"),
    [
        (("seeds = [0]", "seedz = [0]"), "sweep.seedz"),
        (("max_s = 2.0", "max_s = -1"), "episodes.max_s"),
        (("b8 = [8]", "b8 = [0]"), "budgets"),
        (('strategies = ["layered", "bottom"]', 'strategies = ["layerd"]'), "episodes.strategies"),
        (('targets = ["front"]', 'targets = ["behind"]'), "episodes.targets"),
        (
            ("[settings.default]", "[settings.g]\nbottom_layer = { gama = 0.6 }"),
            "settings.g.bottom_layer.gama",
        ),
        (
            ("[settings.default]", "[settings.g]\nbottom_layer = { gamma = 2 }"),
            "settings.g.bottom_layer.gamma",
        ),
    ],
)
def test_bad_key_is_one_line_naming_it(tmp_path: Path, edit: tuple[str, str], named: str) -> None:
    p = tmp_path / "bad.toml"
    assert edit[0] in TINY
    p.write_text(TINY.replace(*edit))
    with pytest.raises(ConfigError) as ei:
        load_sweep(p)
    msg = str(ei.value)
    assert named in msg and "\n" not in msg, msg


def test_cli_bad_config_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(TINY.replace("starts = 3", "startz = 3"))
    assert main(["sweep", "--config", str(p), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "episodes.startz" in err[0]


def test_unreachable_scheduler_one_line(
    tiny_toml: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    addr = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    t0 = time.monotonic()
    rc = main(
        [
            "sweep",
            "--config",
            str(tiny_toml),
            "--scheduler",
            addr,
            "--timeout",
            "2",
            "--out",
            str(tmp_path),
        ]
    )
    # --timeout 2: no hang (the bound is loose: the imports alone took 50 s under a load of 40)
    assert rc == 2 and time.monotonic() - t0 < 150
    err = [
        ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("strata sweep: error")
    ]
    assert len(err) == 1 and addr in err[0]


def test_dry_run_prints_plan_and_cost(
    tiny_toml: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sweep", "--config", str(tiny_toml), "--dry-run", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "train seed 0 budget b8 [8.0] s" in out
    assert "episodes: 6 (1 trainings" in out
    assert "to do: 1 trainings" in out and "min wall on 2 worker(s)" in out
    assert not (tmp_path / "sweep.json").exists()


def test_shipped_sweeps_load() -> None:
    for name in ("small", "paper", "curve", "horizon", "wander"):
        sc, _ = load_sweep(ROOT / "sweeps" / f"{name}.toml")
        assert isinstance(sc, SweepConfig) and sc.sweep.name == name
    # the wander sweep's motion comes from its base config, over the defaults
    from controller.config import load_config

    _, base = load_sweep(ROOT / "sweeps" / "wander.toml")
    assert base is not None and load_config(base).explorer.torques == "wander"
    paper, _ = load_sweep(ROOT / "sweeps" / "paper.toml")
    assert len(paper.sweep.seeds) >= 5 and len(paper.budgets) >= 4


def test_wilson() -> None:
    lo, hi = wilson(8, 10)  # the textbook value: 0.490-0.943
    assert lo == pytest.approx(0.4902, abs=1e-3) and hi == pytest.approx(0.9433, abs=1e-3)
    assert wilson(0, 5)[0] == 0.0 and wilson(5, 5)[1] == 1.0


def test_outputs_written(serial_run: dict[str, object], tmp_path: Path) -> None:
    import json

    from controller.sweep import report

    doc = serial_run["raw"]
    paths = report.write(doc, tmp_path)  # type: ignore[arg-type]
    names = sorted(p.name for p in paths)
    assert names == ["learning_curve.png", "success_per_target.png", "sweep.json", "sweep.md"]
    back = json.loads((tmp_path / "sweep.json").read_text())
    assert len(back["episodes"]) == 6 and back["trainings"][0]["module_counts"]
    md = (tmp_path / "sweep.md").read_text()
    assert "| default | b8 |" in md and "95 % (seeds)" in md
    # the figures the docs quote from a sweep are printed by it, pooled and per training
    eps = back["episodes"]
    held = sum(e["success"] for e in eps)
    reached = sum(e["reached"] for e in eps)
    assert f"- Held {held} of {reached} one-tick reaches." in md
    assert "Pooled over targets" in md and "none held in" in md
    for p in paths:
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_summary_counts_held_beside_one_tick_and_times_the_first_reach() -> None:
    """A cell's success is the held count, the one-tick count beside it; its time is
    the first reach of the held episodes (an episode's time_s runs on to the end of the
    hold)."""
    from types import SimpleNamespace

    from controller.sweep import report

    sc = SimpleNamespace(
        sweep=SimpleNamespace(seeds=(1,)),
        settings={"default": {}},
        budgets={"b": (60.0,)},
        episodes=SimpleNamespace(targets=("front",), strategies=("bottom",)),
    )
    trainings = [{"budget": "b", "settings": "default", "explore_s": 60.0}]
    base = {"seed": 1, "budget": "b", "settings": "default", "target": "front"}
    episodes = [
        {
            **base,
            "strategy": "bottom",
            "success": True,
            "reached": True,
            "time_s": 12.0,
            "reach_time_s": 10.0,
        },
        {
            **base,
            "strategy": "bottom",
            "success": True,
            "reached": True,
            "time_s": 16.0,
            "reach_time_s": 14.0,
        },
        {
            **base,
            "strategy": "bottom",
            "success": False,
            "reached": True,
            "time_s": 45.0,
            "reach_time_s": 30.0,
        },  # reached, not held
        {
            **base,
            "strategy": "bottom",
            "success": False,
            "reached": False,
            "time_s": 45.0,
            "reach_time_s": None,
        },
    ]
    (cell,) = report.summarize(sc, trainings, episodes)
    assert (cell["successes"], cell["reached_one_tick"], cell["n"]) == (2, 3, 4)
    assert cell["time_median_s"] == 12.0  # median of 10 and 14, not of 12 and 16
