"""The run config as one typed tree: real TOML files in, one-line errors naming the
dotted key, the recorded dict round trip, KEY=VALUE overrides typed by their field."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from controller.config import (
    DEFAULTS_PATH,
    StrataConfig,
    learning_config,
    load_config,
    merge_config,
    parse_overrides,
)
from controller.learning import LearningConfig
from hal.can.config import CanConfig
from hal.coerce import deep_merge
from hal.drive import DriveConfig, TimeoutAction
from hal.errors import ConfigError
from hal.tomlconfig import read_toml

ROOT = Path(__file__).resolve().parents[2]
ROBOT_TOML = ROOT / "deploy" / "robot.toml"


def _load(tmp_path: Path, text: str) -> StrataConfig:
    f = tmp_path / "user.toml"
    f.write_text(text)
    return load_config(f)


@pytest.mark.parametrize(
    ("text", "msg"),
    [
        # a bad type
        ('[hal]\nperiod_s = "fast"\n', "hal.period_s must be a number > 0, got 'fast'"),
        ("[hal.drive]\ntimeout_action = 3\n", "hal.drive.timeout_action must be one of 'idle', 'hold', got 3"),
        ("[can]\nbitrate = true\n", "can.bitrate must be an integer > 0, got True"),
        ("seed = 1.5\n", "seed must be an integer >= 0, got 1.5"),
        ("[can]\nemulate = 1\n", "can.emulate must be true or false, got 1"),
        ('[robot]\nid = "a/b"\n', "robot.id must be a non-empty name without / * $ # ?, got 'a/b'"),
        # an unknown key
        ("[hal]\nperod_s = 0.1\n", "unknown setting hal.perod_s; known here: backend, period_s,"),
        ("[can]\nnode_idz = [0, 1]\n", "unknown setting can.node_idz; known here: interface,"),
        ("[nonsense]\nx = 1\n", "unknown setting nonsense; known here: seed, robot,"),
        ("[learning.upper]\ntopk = 2\n", "unknown setting learning.upper.topk; known here: top_k,"),
        # out of range
        ("[hal]\nperiod_s = 0\n", "hal.period_s must be a number > 0, got 0"),
        ("[hal.drive]\ntorque_limit_nm = -1\n", "hal.drive.torque_limit_nm must be a number > 0, got -1"),
        ("[can]\nnode_ids = [3, 3]\n", "can.node_ids must be two different ids in 0..63 [left, right], got [3, 3]"),
        ("[can]\ndirection = [1, 0]\n", "can.direction must be +1 or -1 per wheel [left, right], got [1, 0]"),
        ("[vision]\ngoal_hsv_lo = [200, 0, 0]\n", "vision.goal_hsv_lo must be three integers, H in 0..179"),
        ("[explorer]\nhold_max_s = 0.1\n", "explorer.hold_max_s must be >= explorer.hold_min_s (0.3), got 0.1"),
        ("[learning.bottom_layer]\ngamma = 1.0\n", "learning.bottom_layer.gamma must be in (0, 1), got 1.0"),
        ('[hal]\nbackend = "warp"\n', "hal.backend must be one of 'can', 'sim', got 'warp'"),
        # a wrong nested table type
        ("hal = 3\n", "hal must be a table, got 3"),
        ("[hal]\ndrive = 0.5\n", "hal.drive must be a table, got 0.5"),
        ("[can]\ncameras = 1\n", "can.cameras must be a table, got 1"),
        ("[can.cameras]\nwide = 1\n", "can.cameras.wide must be a table, got 1"),
        ("[learning]\nbottom_layer = [1]\n", "learning.bottom_layer must be a table, got [1]"),
    ],
)  # fmt: skip
def test_a_bad_file_is_one_line_naming_the_key(tmp_path: Path, text: str, msg: str) -> None:
    with pytest.raises(ConfigError) as exc:
        _load(tmp_path, text)
    assert str(exc.value).startswith(msg), str(exc.value)
    assert "\n" not in str(exc.value)


def test_the_dataclass_defaults_are_strata_toml() -> None:
    cfg = load_config()
    assert cfg == StrataConfig()
    raw = read_toml(DEFAULTS_PATH)
    assert {k: v for k, v in cfg.to_dict().items() if k != "learning"} == {
        k: v for k, v in raw.items() if k != "learning"
    }
    assert cfg.learning == LearningConfig()  # [learning] is empty: the learner's defaults


def test_the_robot_file_loads_typed(tmp_path: Path) -> None:
    cfg = load_config(ROBOT_TOML, seed=4)
    assert cfg.hal.backend == "can" and cfg.hal.drive.timeout_action is TimeoutAction.IDLE
    assert isinstance(cfg.can, CanConfig) and cfg.can.node_ids == (0, 1)
    assert cfg.can.direction == (1, -1) and isinstance(cfg.can.gear_ratio, float)
    # the camera tables are the camera backend's own: kept open, as the file has them
    omni = cfg.can.cameras["omni"]
    assert (omni["model"], omni["cx"], omni["crop"]) == ("omni", 64.0, [80, 0, 480, 480])
    assert cfg.seed == 4 and cfg.learning.seed == 4  # the learner's seed is the run's
    assert isinstance(cfg.hal.drive, DriveConfig)


def test_to_dict_is_the_merged_toml_and_builds_back(tmp_path: Path) -> None:
    text = ROBOT_TOML.read_text() + "\n[learning.bottom_layer]\ntheta_add = 0.7\n"
    cfg = _load(tmp_path, text)
    d = cfg.to_dict()
    merged = deep_merge(read_toml(DEFAULTS_PATH), read_toml(tmp_path / "user.toml"))
    # what a run records: every table as the merged files hold it (the learner's in full)
    for k in merged:
        if k != "learning":
            assert d[k] == merged[k], k
    assert (
        d["learning"]
        == LearningConfig.from_dict({"seed": 0, "bottom_layer": {"theta_add": 0.7}}).to_dict()
    )
    # through JSON, as a log and strata run's --run-config hold it
    run_config = tmp_path / "run-config.json"
    run_config.write_text(json.dumps(d, indent=2))
    back = StrataConfig.from_dict(json.loads(run_config.read_text()))
    assert back == cfg and back.to_dict() == d
    assert learning_config(json.loads(run_config.read_text())) == cfg.learning


def test_the_learners_seed_follows_the_run_unless_set(tmp_path: Path) -> None:
    assert load_config(seed=9).learning.seed == 9
    assert _load(tmp_path, "seed = 2\n[learning]\nseed = 3\n").learning.seed == 3
    cfg = load_config(seed=5)
    assert merge_config(cfg, {"seed": 6}).learning.seed == 6
    assert merge_config(cfg, {"seed": 6, "learning": {"seed": 1}}).learning.seed == 1
    assert learning_config(cfg, seed=8).seed == 8 and cfg.learning.seed == 5


def test_parse_overrides_types_each_value_by_its_field() -> None:
    over = parse_overrides(
        [
            "hal.period_s=0.05",
            "hal.backend=can",
            "robot.id=123",  # a string field: "123", not 123
            "can.emulate=true",
            "can.interface=virtual",
            "can.node_ids=[2, 3]",
            "hal.drive.timeout_action=hold",
            "learning.strategy.require_progress=true",
            "learning.bottom.cameras=['omni']",
            "can.cameras.wide.source=0",  # an open table: TOML's own type
        ]
    )
    assert over["hal"] == {"period_s": 0.05, "backend": "can", "drive": {"timeout_action": "hold"}}
    assert over["robot"]["id"] == "123" and over["can"]["emulate"] is True
    assert over["can"]["node_ids"] == [2, 3] and over["can"]["cameras"]["wide"]["source"] == 0
    cfg = load_config(overrides=over)
    assert cfg.hal.period_s == 0.05 and cfg.can.node_ids == (2, 3) and cfg.robot.id == "123"
    assert cfg.learning.strategy.require_progress is True
    assert cfg.learning.bottom.cameras == ("omni",)
    assert cfg.can.cameras["omni"] == {"source": ""}  # the other camera table is kept
    # relative to a table: evaluate's --set and refit's variants, the [learning] keys
    lover = parse_overrides(
        ["bottom_layer.gamma=0.6", "bottom_layer.discount_per=second"], LearningConfig
    )
    assert lover == {"bottom_layer": {"gamma": 0.6, "discount_per": "second"}}
    assert LearningConfig.from_dict(lover).bottom_layer.theta_add == 0.85
    with pytest.raises(ConfigError, match="unknown setting learning.bottom_layer.gama"):
        parse_overrides(["bottom_layer.gama=0.9"], LearningConfig)
    assert parse_overrides(["robot.id='r1'"]) == {"robot": {"id": "r1"}}  # TOML quotes
    # refit's variants: a layer's keys, named as the [learning.bottom_layer] table's
    from controller.learning import LayerConfig

    assert parse_overrides(["gamma=0.9", "discount_per=step"], LayerConfig) == {
        "gamma": 0.9,
        "discount_per": "step",
    }
    with pytest.raises(ConfigError, match=r"^learning\.bottom_layer\.gamma must be in \(0, 1\)"):
        parse_overrides(["gamma=2"], LayerConfig, "learning.bottom_layer")


@pytest.mark.parametrize(
    ("items", "msg"),
    [
        (["hal.period_s=fast"], "hal.period_s must be a number > 0, got 'fast'"),
        (["hal.period_s=0"], "hal.period_s must be a number > 0, got 0"),
        (["hal.perod_s=1"], "unknown setting hal.perod_s; known here:"),
        (["hal.period_s.x=1"], "unknown setting hal.period_s.x: hal.period_s is not a table"),
        (["can.emulate=1"], "can.emulate must be true or false, got 1"),
        (["hal.backend=warp"], "hal.backend must be one of 'can', 'sim', got 'warp'"),
        (["period_s"], "expected KEY=VALUE"),
        (["seed=1", "seed=2"], "seed is given twice"),
    ],
)
def test_bad_overrides_are_one_line_naming_the_key(items: list[str], msg: str) -> None:
    with pytest.raises(ConfigError) as exc:
        parse_overrides(items)
    assert str(exc.value).startswith(msg) and "\n" not in str(exc.value)


def test_settings_are_attributes_checked_when_set_and_not_a_mapping() -> None:
    cfg = load_config()
    assert cfg.can.node_ids == (0, 1) and cfg.hal.drive.timeout_action.value == "idle"
    cfg.hal.backend = "can"  # checked as a file's value is
    assert cfg.hal.backend == "can"
    with pytest.raises(ConfigError, match="hal.period_s must be a number > 0, got 0"):
        cfg.hal.period_s = 0
    with pytest.raises(ConfigError, match="unknown setting hal.perod_s"):
        cfg.hal.perod_s = 1  # type: ignore[attr-defined]
    cfg.can.update({"interface": "virtual", "heartbeat_period_s": 0.05})
    assert cfg.can.interface == "virtual" and cfg.can.heartbeat_period_s == 0.05
    # a consumer still reading the config as a dict fails loudly, not silently
    with pytest.raises(TypeError):
        cfg["hal"]  # type: ignore[index]
    with pytest.raises(AttributeError):
        cfg.get("hal")  # type: ignore[attr-defined]
    assert cfg.to_dict()["hal"]["backend"] == "can"


def test_the_can_node_id_limit_is_the_protocols() -> None:
    from hal.can import config, protocol

    assert config.MAX_NODE_ID == protocol.MAX_NODE_ID


def test_the_config_loads_without_can_pybullet_zenoh_or_cv2() -> None:
    code = (
        "import sys, controller.config as c; c.load_config(); "
        "print(sorted(m for m in ('can', 'pybullet', 'zenoh', 'cv2') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert out.stdout.strip() == "[]"
