"""controller.security reads the shipped configs back: who each runs as, what the
hal's ACL lets each identity put on, and that the files fit together."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import zenoh

from controller.security import (
    Identity,
    cert_common_name,
    describe,
    dictionary_users,
    may_put,
    report,
)
from hal.errors import ConfigError
from tests.security.conftest import DEPLOY, shipped

HAL = shipped("hal")
PEERS = ("controller", "vision", "recorder", "operator")


def test_describe_names_each_shipped_identity() -> None:
    ids = {name: describe(shipped(name)) for name in ("hal", *PEERS)}
    assert {n: i.user for n, i in ids.items()} == {
        "hal": "strata-hal",
        "controller": "strata-controller",
        "vision": "strata-vision",
        "recorder": "strata-recorder",
        "operator": "strata-operator",
    }
    # Every peer that accepts links enforces an ACL of its own (docs/security.md).
    assert [n for n, i in ids.items() if i.acl_enabled] == ["hal", "controller"]
    assert ids["hal"].default_permission == "deny"
    assert ids["hal"].accepts_users == (
        "strata-controller",
        "strata-vision",
        "strata-recorder",
        "strata-operator",
    )
    assert ids["controller"].accepts_users == ("strata-vision", "strata-recorder")
    assert ids["recorder"].accepts_users == ()
    assert ids["hal"].connect == ()  # the hal only accepts: see hal.json5
    assert all(i.placeholder_password and i.cert_common_name is None for i in ids.values())
    assert all(any("placeholder" in p for p in i.problems) for i in ids.values())


def test_may_put_per_the_hal_acl() -> None:
    assert may_put(HAL, describe(shipped("controller"))) == [
        "strata/*/wheels/command",
        "strata/*/learner/**",
    ]
    assert may_put(HAL, "strata-vision") == ["strata/*/vision/**"]
    assert may_put(HAL, "strata-recorder") == []
    assert may_put(HAL, "strata-operator") == []
    assert may_put(HAL, "strata-mallory") == []
    assert may_put(HAL, Identity(config_file="-")) == []  # anonymous


def test_report_lines_for_doctor() -> None:
    lines = report(shipped("controller"), HAL)
    assert lines[1] == "  identity: user 'strata-controller' (password set)"
    assert "access control in this config: ENABLED (default allow)" in lines[4]
    assert any(
        ln.endswith("strata-controller on: strata/*/wheels/command, strata/*/learner/**")
        for ln in lines
    )
    assert any("WARNING: the password is a shipped placeholder" in ln for ln in lines)
    assert any(
        ln.endswith("strata-recorder on: nothing") for ln in report(shipped("recorder"), HAL)
    )
    # The hal's own file holds an ACL, so it is used without --acl.
    assert "ENABLED (default deny)" in "\n".join(report(HAL))
    assert report(shipped("vision"))[-1] == (
        "  may put on: not known (pass --acl with the hal's config)"
    )


def _write(tmp_path: Path, name: str, body: dict) -> str:
    p = tmp_path / name
    p.write_text(json.dumps(body))
    return str(p)


def test_acl_variants(tmp_path: Path) -> None:
    rule = {
        "id": "r",
        "messages": ["put"],
        "flows": ["ingress"],
        "permission": "deny",
        "key_exprs": ["strata/*/wheels/command"],
    }
    allow_all = _write(
        tmp_path,
        "allow.json5",
        {
            "access_control": {
                "enabled": True,
                "default_permission": "allow",
                "rules": [rule],
                "subjects": [{"id": "everyone"}],
                "policies": [{"rules": ["r"], "subjects": ["everyone"]}],
            }
        },
    )
    assert may_put(allow_all, "strata-controller") == ["**"]
    assert any(
        ln.endswith("on any key except strata/*/wheels/command")
        for ln in report(shipped("controller"), allow_all)
    )
    # An explicit deny beats an allow (Zenoh's priority), an egress rule is not a put-in.
    both = _write(
        tmp_path,
        "both.json5",
        {
            "access_control": {
                "enabled": True,
                "default_permission": "deny",
                "rules": [
                    rule,
                    {
                        **rule,
                        "id": "a",
                        "permission": "allow",
                        "key_exprs": ["strata/*/wheels/command", "strata/*/clock"],
                    },
                    {
                        **rule,
                        "id": "e",
                        "permission": "allow",
                        "flows": ["egress"],
                        "key_exprs": ["strata/**"],
                    },
                ],
                "subjects": [{"id": "c", "usernames": ["strata-controller"]}],
                "policies": [{"rules": ["r", "a", "e"], "subjects": ["c"]}],
            }
        },
    )
    assert may_put(both, "strata-controller") == ["strata/*/clock"]
    assert may_put(both, "strata-vision") == []
    off = _write(tmp_path, "off.json5", {"access_control": {"enabled": False}})
    assert may_put(off, "anyone") == ["**"]
    assert any("access control is OFF" in ln for ln in report(shipped("vision"), off))


def test_bad_input_gives_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        describe(str(tmp_path / "missing.json5"))
    bad = tmp_path / "bad.json5"
    bad.write_text("{mode: peer,,}")
    with pytest.raises(ConfigError, match="could not be loaded"):
        describe(str(bad))
    schema = _write(
        tmp_path, "schema.json5", {"access_control": {"enabled": True, "rules": [{"id": "x"}]}}
    )
    with pytest.raises(ConfigError, match="key_exprs"):  # Zenoh's own schema check
        may_put(schema, "x")
    dict_file = tmp_path / "users.txt"
    dict_file.write_text("# replace the passwords\nstrata-vision:pw\n")
    with pytest.raises(ConfigError, match="users.txt:1"):
        dictionary_users(dict_file)
    with pytest.raises(ConfigError, match="not a PEM certificate"):
        cert_common_name(dict_file)
    # A config whose dictionary is broken still describes, with the problem said.
    cfg = _write(
        tmp_path,
        "peer.json5",
        {
            "transport": {
                "auth": {
                    "usrpwd": {"user": "u", "password": "p", "dictionary_file": str(dict_file)}
                }
            }
        },
    )
    ident = describe(cfg)
    assert ident.user == "u" and not ident.placeholder_password
    assert any("users.txt:1" in p for p in ident.problems)
    # Zenoh opens a relative dictionary from the working directory, not the file's.
    rel = _write(
        tmp_path,
        "rel.json5",
        {
            "transport": {
                "auth": {
                    "usrpwd": {"user": "u", "password": "p", "dictionary_file": "users-nowhere.txt"}
                }
            },
            "connect": {"endpoints": ["tcp/192.168.1.20:7447"]},
        },
    )
    problems = "\n".join(describe(rel).problems)
    assert "users-nowhere.txt not found (relative paths" in problems
    assert "usrpwd over plain tcp" in problems


def _usrpwd(name: str) -> dict:
    return json.loads(zenoh.Config.from_file(shipped(name)).get_json("transport/auth/usrpwd"))


def _dictionary(name: str) -> dict[str, str]:
    path = _usrpwd(name)["dictionary_file"]
    return dict(line.split(":", 1) for line in (DEPLOY.parent.parent / path).read_text().split())


def test_shipped_credentials_fit_together() -> None:
    """Who connects to whom (docs/security.md): each acceptor's dictionary holds the
    same password its connecting peers present, and the controller's password sits in
    the hal's dictionary only."""
    connects_to = {
        "controller": ["hal"],
        "vision": ["hal", "controller"],
        "recorder": ["hal", "controller", "vision"],
        "operator": ["hal"],
    }
    for peer, targets in connects_to.items():
        cred = _usrpwd(peer)
        for target in targets:
            assert _dictionary(target).get(cred["user"]) == cred["password"], (peer, target)
    holders = [n for n in ("hal", "controller", "vision") if "strata-controller" in _dictionary(n)]
    assert holders == ["hal"]


def test_paths_cover_relays(tmp_path: Path) -> None:
    """doctor's paths: no identity but the controller reaches the wheels by any path
    in the shipped configs; with the controller's own ACL switched off the recorder's
    relayed path shows (and the signature is then what refuses it)."""
    from controller.security import paths

    def lines(name: str, folder: Path = DEPLOY) -> str:
        return "\n".join(paths(str(folder / f"{name}.json5"), str(folder / "hal.json5")))

    assert "put wheels/command: reaches the hal directly" in lines("controller")
    for name in ("vision", "recorder", "operator"):
        assert "put wheels/command: no path" in lines(name)
        assert "query sim/place: no path" in lines(name)
    assert "query wheels/rearm: reaches the hal directly" in lines("operator")
    assert "query wheels/rearm: no path" in lines("recorder")
    for f in DEPLOY.iterdir():
        (tmp_path / f.name).write_bytes(f.read_bytes())
    ctl = tmp_path / "controller.json5"
    ctl.write_text(ctl.read_text().replace("enabled: true", "enabled: false"))
    relayed = lines("recorder", tmp_path)
    assert "put wheels/command: reaches the hal relayed by strata-controller" in relayed
    assert "signed with a controller key" in relayed
