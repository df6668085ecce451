"""Signed commands: the hal applies a wheel command, a rearm or a place only if it
carries an HMAC made with a key of a role allowed to send it.

Why not only ACLs (docs/security.md, "Why commands are signed"): a Zenoh ACL sees the
link a message arrived on, not who wrote it. A peer that accepts a client link routes
that client's puts onward over its own authenticated link, where the hal's ACL sees
the forwarder's identity; and under user/password authentication the controller cannot
identify the hal's link (it opened it), so a default-deny ACL on the controller is not
expressible. A signature travels with the message over any path, so no relay, client
or peer mode, usrpwd or mTLS, gives a non-controller identity the wheels.

Key files hold one ``ROLE HEX`` line per role (32 random bytes as 64 hex digits,
``#`` comments allowed; make them with ``deploy/security/make-keys.sh``): the hal's
file holds every role it accepts, the controller's only ``controller``, an operator's
only ``operator``. Keys are per robot: the MAC also covers the key expression, which
names the robot, and a line ``ROLE@ROBOT HEX`` holds a key for that robot's key
expressions only (``make-keys.sh OUT_DIR ROBOT`` writes those), so one controller
driving several robots (``strata run --robots N`` on a secured bus) holds each
robot's own key in one file, and a robot whose hal file leaks gives no other robot's
wheels. A robot's own line wins over a plain ``ROLE HEX`` line.

The MAC (HMAC-SHA256, first 16 bytes) covers the key expression, the envelope (seq,
stamp, type tag, role) and the payload; the stamp is checked against the command
timeout and the tick against the current one, so a captured command cannot be
replayed later.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
import stat
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from controller import messages
from controller.config import robot_id_problem
from controller.messages import Envelope, MessageError
from hal.errors import ConfigError

log = logging.getLogger(__name__)

#: role -> the byte that names it in a signed envelope
ROLES = {"controller": 1, "operator": 2}
_ROLE_NAMES = {v: k for k, v in ROLES.items()}

#: topic / query -> the roles whose signature the hal accepts on it
MAY_SEND: dict[str, frozenset[str]] = {
    "wheels/command": frozenset({"controller"}),
    "wheels/rearm": frozenset({"controller", "operator"}),
    "sim/place": frozenset({"controller"}),
}

#: the type tag of a query's envelope (queries carry JSON, not a message type)
QUERY_TAG = b"QRY1"

_DOMAIN = b"strata-sig-v1\x00"
KEY_BYTES = 32


def _mac(key: bytes, key_expr: str, signed_part: bytes, payload: bytes) -> bytes:
    msg = _DOMAIN + key_expr.encode() + b"\x00" + signed_part + payload
    return hmac.new(key, msg, hashlib.sha256).digest()[:16]


@dataclass(frozen=True)
class Keys:
    """The keys of one key file: by role (every robot), and by (role, robot)."""

    path: str = ""
    by_role: dict[str, bytes] = field(default_factory=dict)
    by_robot: dict[tuple[str, str], bytes] = field(default_factory=dict)

    @cached_property
    def roles(self) -> frozenset[str]:
        """Every role a key is held for (once: :meth:`verifies` runs on every sample)."""
        return frozenset(self.by_role) | {r for r, _ in self.by_robot}

    @property
    def signer(self) -> str | None:
        """The role this peer signs as: its only role, else ``controller`` if held."""
        roles = self.roles
        if len(roles) == 1:
            return next(iter(roles))
        return "controller" if "controller" in roles else None

    def key(self, role: str, key_expr: str) -> bytes | None:
        """``role``'s key for ``key_expr``: its robot's own, else the role's plain one."""
        parts = str(key_expr).split("/", 2)
        robot = parts[1] if len(parts) == 3 and parts[0] == "strata" else None
        if robot is not None and (role, robot) in self.by_robot:
            return self.by_robot[(role, robot)]
        return self.by_role.get(role)

    def verifies(self, topic: str) -> bool:
        """True if this peer holds a key of a role allowed on ``topic``: then every
        message on it must carry a valid signature."""
        return bool(MAY_SEND.get(topic, frozenset()) & self.roles)

    def sign(self, key_expr: str, seq: int, stamp_ns: int, tag: bytes, payload: bytes) -> bytes:
        """The signed attachment of a put (or a query) on ``key_expr``."""
        role = self.signer
        if role is None:
            raise ConfigError(f"key file {self.path} holds no single role to sign as")
        key = self.key(role, key_expr)
        if key is None:
            raise ConfigError(f"key file {self.path} holds no {role} key for {key_expr}")
        env = Envelope(seq, stamp_ns, tag, ROLES[role])
        return env.signed_part + _mac(key, key_expr, env.signed_part, payload)

    def verify(self, topic: str, key_expr: str, env: Envelope, payload: bytes) -> None:
        """Raise :class:`MessageError` (``unsigned``, ``role_refused``, ``bad_signature``)
        unless ``env`` carries a valid signature of a role allowed on ``topic``."""
        if env.role is None or env.mac is None:
            raise MessageError("unsigned", f"{key_expr}: no signature")
        role = _ROLE_NAMES.get(env.role)
        if role is None or role not in MAY_SEND.get(topic, frozenset()):
            raise MessageError("role_refused", f"{key_expr}: role {role or env.role} may not")
        key = self.key(role, key_expr)
        if key is None or not hmac.compare_digest(
            env.mac, _mac(key, key_expr, env.signed_part, payload)
        ):
            raise MessageError("bad_signature", f"{key_expr}: signature does not verify")

    def sign_query(self, key_expr: str, payload: bytes, stamp_ns: int) -> bytes:
        return self.sign(key_expr, 0, stamp_ns, QUERY_TAG, payload)


def load_keys(path: str | os.PathLike[str] | None) -> Keys:
    """The keys in ``path`` (empty: none, the unsigned loopback default); one-line
    :class:`ConfigError` for a missing or malformed file. A file others may read is
    loaded with a warning (a key another user can read is that user's)."""
    if not path:
        return Keys()
    p = Path(path)
    try:
        text = p.read_text()
        mode = p.stat().st_mode
    except OSError as exc:
        raise ConfigError(f"key file {p}: {exc.strerror or exc}") from None
    by_role: dict[str, bytes] = {}
    by_robot: dict[tuple[str, str], bytes] = {}
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        role, _, robot = parts[0].partition("@") if parts else ("", "", "")
        if len(parts) != 2 or role not in ROLES or (parts[0].endswith("@") and not robot):
            raise ConfigError(
                f"key file {p} line {n}: expected 'ROLE HEX' or 'ROLE@ROBOT HEX' with ROLE "
                f"one of {sorted(ROLES)}"
            )
        if robot and robot_id_problem(robot):
            raise ConfigError(
                f"key file {p} line {n}: {robot!r} is not a robot id ({robot_id_problem(robot)})"
            )
        try:
            key = bytes.fromhex(parts[1])
        except ValueError:
            raise ConfigError(f"key file {p} line {n}: the key is not hex") from None
        if len(key) < 16:
            raise ConfigError(f"key file {p} line {n}: a key needs >= 16 bytes, got {len(key)}")
        if (role, robot) in by_robot or (not robot and role in by_role):
            raise ConfigError(f"key file {p} line {n}: a second key for {parts[0]}")
        if robot:
            by_robot[(role, robot)] = key
        else:
            by_role[role] = key
    if not by_role and not by_robot:
        raise ConfigError(f"key file {p} holds no key")
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        log.warning("key file %s is readable by others (chmod 600 it)", p)
    return Keys(str(p), by_role, by_robot)


def check_stamp(stamp_ns: int, now_ns: int, max_age_s: float) -> None:
    """``old_stamp`` / ``future_stamp`` unless ``stamp_ns`` is within ``max_age_s`` of
    now (both clocks: the sender's and this machine's; a robot needs them synchronised
    to well under the command timeout, e.g. chrony)."""
    age = (now_ns - stamp_ns) / 1e9
    if age > max_age_s:
        raise MessageError("old_stamp", f"stamp {age:.3f} s old > {max_age_s} s")
    if age < -max_age_s:
        raise MessageError("future_stamp", f"stamp {-age:.3f} s in the future")


def verify_query(
    keys: Keys,
    topic: str,
    key_expr: str,
    attachment: bytes | None,
    payload: bytes,
    now_ns: int,
    max_age_s: float,
) -> None:
    """Check a query's signature and stamp (when ``keys`` verifies ``topic``)."""
    if not keys.verifies(topic):
        return
    env = messages.parse_envelope(attachment)
    if env.tag != QUERY_TAG:
        raise MessageError("wrong_type", f"{key_expr}: not a query envelope")
    keys.verify(topic, key_expr, env, payload)
    check_stamp(env.stamp_ns, now_ns, max_age_s)
