"""Backends found by name: hal.registry's built-in tables, the entry points another
installed package declares (a real ``*.dist-info`` on ``sys.path``, as pip leaves it),
the can backend choosing its cameras and its coupled world through them; and the
Gymnasium registration function that pyproject's ``gymnasium.envs`` entry point names.
"""

from __future__ import annotations

import importlib.metadata
import itertools
import logging
import time
import tomllib
from pathlib import Path
from typing import Any

import gymnasium
import pytest

from controller.config import StrataConfig, load_config
from hal import registry
from hal.errors import ConfigError
from tests.fakes import FakeCamera, FakeHardware

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
ENTRY_POINTS: dict[str, dict[str, str]] = PYPROJECT["project"]["entry-points"]
_channels = itertools.count()


@pytest.fixture
def plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An installed distribution 'strata-fake-plugin' that declares backends of each
    kind: new names, one that tries to replace the built-in 'sim', and a plant whose
    module does not exist."""
    info = tmp_path / "strata_fake_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: strata-fake-plugin\nVersion: 0.1\n"
    )
    (info / "entry_points.txt").write_text(
        "[strata.hal_backends]\n"
        "fakebot = tests.fakes:fake_hardware\n"
        "sim = tests.fakes:fake_hardware\n"
        "[strata.camera_backends]\n"
        "fake = tests.fakes:FakeCamera\n"
        "[strata.can_plants]\n"
        "gone = strata_no_such_module:plant\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_pyproject_declares_exactly_the_built_in_backends() -> None:
    # so an installed package's metadata and a source checkout agree on every name
    assert ENTRY_POINTS[registry.HARDWARE_GROUP] == registry.HARDWARE_BACKENDS
    assert ENTRY_POINTS[registry.CAMERA_GROUP] == registry.CAMERA_BACKENDS
    assert ENTRY_POINTS[registry.CAN_PLANT_GROUP] == registry.CAN_PLANTS


def test_built_in_backends_resolve() -> None:
    from hal.can.hardware import CanHardware
    from hal.opencv_camera import OpenCVCamera
    from sim_backend.can_plant import sim_plant

    assert registry.camera_class("opencv") is OpenCVCamera
    assert registry.can_plant("sim") is sim_plant
    hw = registry.open_hardware("can", _can_config(), seed=0)
    assert isinstance(hw, CanHardware)


def test_an_installed_package_adds_backends_and_cannot_replace_a_built_in(
    plugin: Path, caplog: pytest.LogCaptureFixture
) -> None:
    names = {ep.name for ep in importlib.metadata.entry_points(group=registry.HARDWARE_GROUP)}
    assert "fakebot" in names  # the distribution is really installed on sys.path
    cfg = load_config(overrides={"hal": {"period_s": 0.05}})
    hw = registry.open_hardware("fakebot", cfg, seed=0)
    assert isinstance(hw, FakeHardware) and hw.period_s == 0.05
    assert registry.camera_class("fake") is FakeCamera
    with caplog.at_level(logging.WARNING, logger="hal.registry"):
        table = registry.backends(registry.HARDWARE_BACKENDS, registry.HARDWARE_GROUP)
    assert table["sim"] == "sim_backend.hardware:SimHardware"
    assert "shadows a built-in" in caplog.text
    with pytest.raises(LookupError, match=r"known: can, fakebot, sim"):
        registry.open_hardware("warp", cfg, seed=0)


def _can_config(**can: Any) -> StrataConfig:
    cfg = load_config()
    channel = f"strata-registry-{next(_channels)}-{time.monotonic_ns()}"
    cfg.can.update(interface="virtual", channel=channel, emulate=True, emulate_plant="motor")
    cfg.can.update(can)
    return cfg


def test_the_can_backend_builds_its_cameras_with_the_named_camera_backend(plugin: Path) -> None:
    from hal.can.hardware import CanHardware

    cams = {"front": {"source": "dev0", "width": 16, "height": 12}, "off": {"source": ""}}
    hw = CanHardware(_can_config(camera_backend="fake", cameras=cams), seed=0)
    assert set(hw.cameras) == {"front"}  # an empty source leaves a camera out
    front = hw.cameras["front"]
    assert isinstance(front, FakeCamera) and (front.model.width, front.model.height) == (16, 12)
    with pytest.raises(ConfigError, match=r"can.camera_backend: no camera backend 'nope'"):
        CanHardware(_can_config(camera_backend="nope", cameras=cams), seed=0)


def test_the_can_backend_finds_its_plant_by_name(plugin: Path) -> None:
    from hal.can.hardware import CanHardware

    with pytest.raises(ConfigError, match=r"emulate_plant must be 'motor' or a registered"):
        CanHardware(_can_config(emulate_plant="water"), seed=0)
    with pytest.raises(ConfigError, match=r"emulate_plant = 'gone' needs its backend"):
        CanHardware(_can_config(emulate_plant="gone"), seed=0)
    hw = CanHardware(_can_config(emulate_plant="motor"), seed=0)
    assert hw.world is None and not hw.lockstep


def test_the_gymnasium_entry_point_registers_the_environment_once() -> None:
    target = ENTRY_POINTS["gymnasium.envs"]["strata"]
    ep = importlib.metadata.EntryPoint(name="strata", value=target, group="gymnasium.envs")
    register = ep.load()  # imports the module, which registers already
    from controller.sim.gym_env import StrataNavEnv

    spec = gymnasium.registry.pop("Strata/Nav-v0")  # as if never registered
    try:
        register()
        again = gymnasium.spec("Strata/Nav-v0")
        assert again.entry_point == spec.entry_point
        assert gymnasium.envs.registration.load_env_creator(again.entry_point) is StrataNavEnv
        register()  # idempotent: the spec is the same object
        assert gymnasium.spec("Strata/Nav-v0") is again
    finally:
        gymnasium.registry.setdefault("Strata/Nav-v0", spec)
