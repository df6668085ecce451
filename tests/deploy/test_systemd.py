"""The systemd units of deploy/systemd/: valid (``systemd-analyze verify``), confined
(``systemd-analyze security --offline=true`` rates each at 4.0 or below), and each given
what its peer needs: the hal the CAN socket family and the cameras, the others no
device at all, every one only loopback and the robot's network."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
UNITS = sorted((ROOT / "deploy" / "systemd").glob("*.service"))
#: the highest exposure rating a unit may have (systemd: 0 most confined, 10 none)
MAX_EXPOSURE = 4.0


def _systemd_version() -> int:
    if shutil.which("systemd-analyze") is None:
        return 0
    out = subprocess.run(
        ["systemd-analyze", "--version"], capture_output=True, text=True, timeout=30
    ).stdout
    m = re.search(r"systemd (\d+)", out)
    return int(m[1]) if m else 0


#: ``security --offline`` and ``--threshold`` came with systemd 250
pytestmark = pytest.mark.skipif(
    _systemd_version() < 250,
    reason="systemd-analyze is not installed, or older than 250 (no --offline)",
)


def _settings(unit: Path) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in unit.read_text().splitlines():
        if "=" in line and not line.lstrip().startswith(("#", "[")):
            k, v = line.split("=", 1)
            out.setdefault(k.strip(), []).append(v.strip())
    return out


def test_every_unit_is_found() -> None:
    names = {u.name for u in UNITS}
    assert {
        f"strata-{n}.service" for n in ("can", "hal", "vision", "explorer", "recorder")
    } <= names


def test_units_verify(tmp_path: Path) -> None:
    """``verify`` also checks that each command is executable: the units are copied with
    /opt/strata/ pointing at a stand-in tree (what an install puts there)."""
    fake = tmp_path / "opt"
    for exe in ("venv/bin/strata", "deploy/can-up.sh"):
        (fake / exe).parent.mkdir(parents=True, exist_ok=True)
        (fake / exe).write_text("#!/bin/sh\n")
        (fake / exe).chmod(0o755)
    units = tmp_path / "units"
    units.mkdir()
    for u in UNITS:
        (units / u.name).write_text(u.read_text().replace("/opt/strata/", f"{fake}/"))
    r = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", *sorted(str(p) for p in units.iterdir())],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr


@pytest.mark.parametrize("unit", UNITS, ids=lambda u: u.name)
def test_exposure_at_most_4(unit: Path) -> None:
    r = subprocess.run(
        ["systemd-analyze", "security", "--offline=true", "--threshold=40", str(unit)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d)", r.stdout + r.stderr)
    assert m is not None, r.stdout + r.stderr
    assert float(m[1]) <= MAX_EXPOSURE, (unit.name, m[1])
    assert r.returncode == 0, r.stdout[-2000:]


@pytest.mark.parametrize("unit", UNITS, ids=lambda u: u.name)
def test_each_unit_reaches_only_what_it_needs(unit: Path) -> None:
    s = _settings(unit)
    assert s.get("NoNewPrivileges") == ["yes"]
    assert s.get("ProtectSystem") == ["strict"]
    assert s.get("IPAddressDeny") == ["any"]
    assert s.get("UMask") == ["0077"]
    families = " ".join(s.get("RestrictAddressFamilies", [])).split()
    if unit.name == "strata-can.service":
        assert s["CapabilityBoundingSet"] == ["CAP_NET_ADMIN"]  # `ip link set can0 ...`
        assert "IPAddressAllow" not in s and not {"AF_INET", "AF_INET6"} & set(families)
        return
    assert s.get("CapabilityBoundingSet") == [""]
    assert s.get("User") == ["strata"]
    assert s["IPAddressAllow"][0].split()[0] == "localhost"
    assert {"AF_INET", "AF_INET6"} <= set(families)
    # each peer writes only its own state folder
    assert s["StateDirectory"][0].startswith("strata/")
    if unit.name == "strata-hal.service":
        assert "AF_CAN" in families
        assert s.get("DevicePolicy") == ["closed"]
        assert s.get("DeviceAllow") == ["char-video4linux rw"]
    else:
        assert "AF_CAN" not in families
        assert s.get("PrivateDevices") == ["yes"]
