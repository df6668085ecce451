"""Signed commands with per-robot keys (controller/signing.py): the key files
make-keys.sh writes, read back; a controller holding two robots' keys signs each
robot's command with that robot's key, and each robot's hal verifies its own robot's
only."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from controller import messages as m
from controller.messages import MessageError, parse_envelope
from controller.signing import load_keys
from hal.errors import ConfigError

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "security"
TAG = m.type_tag(m.WheelCommand)


def _keys(tmp_path: Path, robot: str | None) -> dict[str, Path]:
    out = tmp_path / (robot or "plain")
    args = ["sh", str(DEPLOY / "make-keys.sh"), str(out), *([robot] if robot else [])]
    subprocess.run(args, check=True, timeout=30, capture_output=True)
    return {n: out / f"{n}.keys" for n in ("hal", "controller", "operator")}


def _signed(keys_path: Path | str, robot: str, payload: bytes = b"cmd") -> tuple[str, bytes]:
    key_expr = m.key(robot, "wheels/command")
    return key_expr, load_keys(keys_path).sign(key_expr, 7, 123, TAG, payload)


def _verify(hal_keys: Path, key_expr: str, att: bytes, payload: bytes = b"cmd") -> None:
    load_keys(hal_keys).verify("wheels/command", key_expr, parse_envelope(att), payload)


def test_one_controller_file_drives_two_robots_each_with_its_own_key(tmp_path: Path) -> None:
    r0, r1 = _keys(tmp_path, "r0"), _keys(tmp_path, "r1")
    assert r0["hal"].read_text().startswith("controller@r0 ")
    fleet = tmp_path / "fleet-controller.keys"  # what a fleet's controller holds
    fleet.write_text(r0["controller"].read_text() + r1["controller"].read_text())
    fleet.chmod(0o600)
    assert load_keys(fleet).signer == "controller"
    for robot, own, other in (("r0", r0, r1), ("r1", r1, r0)):
        key_expr, att = _signed(fleet, robot)
        _verify(own["hal"], key_expr, att)  # its own hal takes it
        with pytest.raises(MessageError) as e:  # the other robot's hal key does not fit
            _verify(other["hal"], key_expr, att)
        assert e.value.reason == "bad_signature"
    # a leaked r0 hal file signs nothing r1's hal takes, on r1's key expression either
    with pytest.raises(ConfigError, match="no controller key for strata/r1"):
        _signed(r0["controller"], "r1")
    # the operator's robot key may rearm, never drive
    op = load_keys(r1["operator"])
    rearm = m.key("r1", "wheels/rearm")
    att = op.sign(rearm, 0, 5, b"QRY1", b"{}")
    load_keys(r1["hal"]).verify("wheels/rearm", rearm, parse_envelope(att), b"{}")
    att = op.sign(m.key("r1", "wheels/command"), 0, 5, TAG, b"cmd")
    with pytest.raises(MessageError) as e:
        _verify(r1["hal"], m.key("r1", "wheels/command"), att)
    assert e.value.reason == "role_refused"


def test_a_robot_line_wins_over_the_plain_one_and_plain_keys_still_work(tmp_path: Path) -> None:
    plain = _keys(tmp_path, None)
    key_expr, att = _signed(plain["controller"], "r7")
    _verify(plain["hal"], key_expr, att)  # a plain set serves any robot id
    both = tmp_path / "both.keys"
    other = "ab" * 32
    both.write_text(plain["controller"].read_text() + f"controller@r7 {other}\n")
    both.chmod(0o600)
    key_expr, att = _signed(both, "r7")  # r7's own line: the plain hal key does not fit
    with pytest.raises(MessageError):
        _verify(plain["hal"], key_expr, att)
    key_expr, att = _signed(both, "r8")  # any other robot: the plain line
    _verify(plain["hal"], key_expr, att)


@pytest.mark.parametrize(
    ("line", "says"),
    [
        ("controller@ " + "ab" * 32, "ROLE@ROBOT HEX"),
        ("driver@r0 " + "ab" * 32, "ROLE@ROBOT HEX"),
        ("controller@r/0 " + "ab" * 32, "not a robot id"),
        ("controller@r0 " + "ab" * 32 + "\ncontroller@r0 " + "cd" * 32, "a second key"),
        ("controller@r0 zz", "not hex"),
    ],
)
def test_bad_key_lines_are_one_line_errors(tmp_path: Path, line: str, says: str) -> None:
    f = tmp_path / "k.keys"
    f.write_text(line + "\n")
    f.chmod(0o600)
    with pytest.raises(ConfigError, match=says):
        load_keys(f)


def test_a_controller_without_the_robots_key_is_refused_at_the_declaration(
    tmp_path: Path,
) -> None:
    """A fleet key file missing one robot's line: the publisher for that robot's
    commands is refused when declared (one ConfigError naming the key expression), not
    by every put of the run; the robots it holds keys for publish signed."""
    import dataclasses

    from controller.bus import Node
    from controller.run import mesh

    r0 = _keys(tmp_path, "r0")
    bus = dataclasses.replace(mesh(["ctl"])["ctl"], key_file=str(r0["controller"]))
    with Node("explorer", "r0", bus) as node:
        node.publisher("wheels/command").put(b"", seq=1)  # its own robot: signs
    with (
        Node("explorer", "r2", bus) as node,
        pytest.raises(ConfigError, match="no controller key for strata/r2/wheels/command"),
    ):
        node.publisher("wheels/command")


def test_a_robot_id_with_an_at_sign_has_its_own_key(tmp_path: Path) -> None:
    """Robot ids follow the config's rule (an '@' is allowed there): the line's first
    '@' ends the role, so 'controller@a@b' is robot a@b's key."""
    keys = _keys(tmp_path, "a@b")
    key_expr, att = _signed(keys["controller"], "a@b")
    _verify(keys["hal"], key_expr, att)
    with pytest.raises(ConfigError, match="no controller key for strata/a/"):
        _signed(keys["controller"], "a")
