"""Who a Zenoh config authenticates as, and what an ACL lets that identity publish.

Strata's bus is secured by Zenoh itself (``deploy/security/``, ``docs/security.md``):
user/password authentication (``transport/auth/usrpwd``) or mutual TLS proves who is
on the other end of a link, and the hardware peer's ``access_control`` block allows
``put`` on ``strata/*/wheels/command`` from the controller's identity only. This module
reads those configs back, without opening a session, so ``strata doctor`` can say:

* :func:`describe`: which user and which certificate common name a config presents
  when it connects, which users it accepts, whether it enforces an ACL;
* :func:`may_put`: which key expressions an ACL config lets an identity put on;
* :func:`report`: both as printable lines.

Configs are read with ``zenoh.Config.from_file`` and ``get_json`` (Zenoh's own parser
and schema check, so a file Zenoh rejects is rejected here too, with its message).
Passwords are never returned or printed, only whether one is set and whether it is
still a shipped placeholder.

What :func:`may_put` cannot know statically: subjects restricted by ``interfaces``,
``link_protocols`` or ``zids`` are treated as matching (the result is an upper bound of
what the identity may put on), and a key it lists is only reachable if the link that
carries the put was opened by the identity (Zenoh's user/password check authenticates
the connecting side to the listening side only).

Over 400 lines: one model of Zenoh's configs (identities, ACL rules and the paths
between peers) read by every report; split, each part would re-parse the same json5.
"""

from __future__ import annotations

import json
import logging
import ssl
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from hal.errors import ConfigError

log = logging.getLogger(__name__)

#: a password that starts with this is one of the placeholders shipped in deploy/security
PLACEHOLDER_PREFIX = "CHANGE-ME"


@dataclass(frozen=True)
class Identity:
    """What a Zenoh config presents and enforces.

    ``user`` / ``cert_common_name`` are the identities the config proves when it opens a
    link (usrpwd user; common name of ``connect_certificate``, else of
    ``listen_certificate``); ``None`` when it proves none. ``accepts_users`` are the
    user names in its ``dictionary_file`` (the peers allowed to connect to it).
    """

    config_file: str
    user: str | None = None
    has_password: bool = False
    placeholder_password: bool = False
    cert_common_name: str | None = None
    cert_file: str | None = None
    mtls: bool = False
    dictionary_file: str | None = None
    accepts_users: tuple[str, ...] = ()
    acl_enabled: bool = False
    default_permission: str = "deny"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    problems: tuple[str, ...] = field(default_factory=tuple)

    @property
    def name(self) -> str:
        """The identity in one word: the user, else the certificate CN, else 'anonymous'."""
        return self.user or self.cert_common_name or "anonymous"


def _load(config_file: str) -> zenoh.Config:
    path = Path(config_file)
    if not path.is_file():
        raise ConfigError(f"zenoh config file not found: {path}")
    try:
        return zenoh.Config.from_file(str(path))
    except Exception as exc:  # zenoh.ZError carries the parser's / schema's message
        raise ConfigError(f"zenoh config {path} could not be loaded: {exc}") from None


def _get(cfg: zenoh.Config, key: str) -> Any:
    """The value at ``key`` (``a/b/c``) as Python data; None if unset or unknown."""
    try:
        return json.loads(cfg.get_json(key))
    except Exception:  # NoMatchingKey: a key this Zenoh version does not know
        return None


def _endpoints(value: Any) -> tuple[str, ...]:
    """Endpoints as written: a list, or per-mode lists ({peer: [...], ...})."""
    if isinstance(value, list):
        return tuple(str(v) for v in value)
    if isinstance(value, dict):
        return tuple(str(v) for v in value.get("peer", []) or [])
    return ()


def _local_file(path: str, what: str, problems: list[str]) -> Path | None:
    """``path`` as the peer's Zenoh will open it: relative to the working directory
    (not to the config file). None, with the problem said, if it is not there."""
    p = Path(path)
    if p.is_file():
        return p
    problems.append(
        f"{what} {path} not found"
        + (
            ""
            if p.is_absolute()
            else " (relative paths are opened from the working directory, as Zenoh does)"
        )
    )
    return None


def cert_common_name(cert_file: str | Path) -> str | None:
    """The subject common name of a PEM certificate, or None if it has none.

    Uses the standard library's certificate decoder (no extra dependency); raises
    :class:`ConfigError` if the file is missing or not a certificate.
    """
    path = Path(cert_file)
    if not path.is_file():
        raise ConfigError(f"certificate file not found: {path}")
    # CPython's own PEM decoder (its test suite's); the public ssl API only decodes the
    # certificates of live connections, and this needs no extra dependency.
    decode = getattr(getattr(ssl, "_ssl", None), "_test_decode_cert", None)
    if decode is None:
        raise ConfigError(
            "this Python cannot decode certificates offline (ssl._ssl._test_decode_cert is missing)"
        )
    try:
        decoded = decode(str(path))
    except Exception as exc:
        raise ConfigError(f"{path} is not a PEM certificate: {exc}") from None
    for rdn in decoded.get("subject", ()):
        for key, value in rdn:
            if key == "commonName":
                return str(value)
    return None


def dictionary_users(dictionary_file: str | Path) -> tuple[str, ...]:
    """User names of a Zenoh usrpwd dictionary (``user:password`` per line; Zenoh
    allows no comments). Raises :class:`ConfigError` on a line Zenoh would reject."""
    path = Path(dictionary_file)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"usrpwd dictionary {path} cannot be read: {exc}") from None
    users: list[str] = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        user, sep, password = line.partition(":")
        if not sep or not user.strip() or not password.strip():
            raise ConfigError(
                f"{path}:{n}: expected 'user:password' (Zenoh allows no "
                f"comments or empty fields in a dictionary)"
            )
        users.append(user.strip())
    return tuple(users)


def describe(config_file: str) -> Identity:
    """Read a Zenoh json5 config: the identity it presents, the users it accepts,
    whether it enforces an ACL. Raises :class:`ConfigError` if Zenoh cannot load it."""
    cfg = _load(config_file)
    problems: list[str] = []
    usrpwd = _get(cfg, "transport/auth/usrpwd") or {}
    user = usrpwd.get("user") or None
    password = usrpwd.get("password") or ""
    if user and not password:
        problems.append(f"user {user!r} has no password: Zenoh will not authenticate it")
    placeholder = bool(password) and password.startswith(PLACEHOLDER_PREFIX)
    if placeholder:
        problems.append("the password is a shipped placeholder: replace it")

    dict_file = usrpwd.get("dictionary_file") or None
    accepts: tuple[str, ...] = ()
    dict_path = _local_file(dict_file, "dictionary_file", problems) if dict_file else None
    if dict_path is not None:
        try:
            accepts = dictionary_users(dict_path)
        except ConfigError as exc:
            problems.append(str(exc))

    tls = _get(cfg, "transport/link/tls") or {}
    cert = tls.get("connect_certificate") or tls.get("listen_certificate") or None
    cn = None
    cert_path = _local_file(cert, "certificate", problems) if cert else None
    if cert_path is not None:
        try:
            cn = cert_common_name(cert_path)
        except ConfigError as exc:
            problems.append(str(exc))

    listen = _endpoints(_get(cfg, "listen/endpoints"))
    connect = _endpoints(_get(cfg, "connect/endpoints"))
    if user and any(
        e.startswith("tcp/") and not e.startswith(("tcp/127.", "tcp/[::1]", "tcp/localhost"))
        for e in (*listen, *connect)
    ):
        problems.append(
            "usrpwd over plain tcp off this machine: traffic is readable and "
            "a man in the middle can take over the session (use tls/)"
        )

    acl = _get(cfg, "access_control") or {}
    return Identity(
        config_file=str(config_file),
        user=user,
        has_password=bool(password),
        placeholder_password=placeholder,
        cert_common_name=cn,
        cert_file=cert,
        mtls=bool(tls.get("enable_mtls")),
        dictionary_file=dict_file,
        accepts_users=accepts,
        acl_enabled=bool(acl.get("enabled")),
        default_permission=str(acl.get("default_permission") or "deny"),
        listen=listen,
        connect=connect,
        problems=tuple(problems),
    )


def _subject_matches(subject: dict[str, Any], user: str | None, cn: str | None) -> bool:
    """Zenoh's subject test for what we know statically: an absent list is a wildcard,
    a present one must contain the identity's value (lists AND together)."""
    names = subject.get("usernames")
    if names is not None and (user is None or user not in names):
        return False
    cns = subject.get("cert_common_names")
    return not (cns is not None and (cn is None or cn not in cns))


def _put_rules(
    acl_config_file: str, identity: Identity | str
) -> tuple[dict[str, Any], list[str], list[str]]:
    cfg = _load(acl_config_file)
    acl = _get(cfg, "access_control") or {}
    if isinstance(identity, Identity):
        user, cn = identity.user, identity.cert_common_name
    else:  # a bare name: the user name and the certificate CN are the same in Strata
        user = cn = str(identity)
    rules = {r["id"]: r for r in acl.get("rules") or []}
    subjects = {s["id"]: s for s in acl.get("subjects") or []}
    matched = {sid for sid, s in subjects.items() if _subject_matches(s, user, cn)}
    allow: list[str] = []
    deny: list[str] = []
    for policy in acl.get("policies") or []:
        if not matched.intersection(policy.get("subjects") or []):
            continue
        for rid in policy.get("rules") or []:
            rule = rules.get(rid)
            if rule is None:  # Zenoh refuses such a config; say so rather than guess
                raise ConfigError(f"{acl_config_file}: policy names unknown rule {rid!r}")
            if "put" not in rule.get("messages", []):
                continue
            if "ingress" not in (rule.get("flows") or ["ingress", "egress"]):
                continue
            target = allow if rule.get("permission") == "allow" else deny
            for ke in rule.get("key_exprs") or []:
                if ke not in target:
                    target.append(ke)
    return acl, allow, deny


def may_put(acl_config_file: str, identity: Identity | str) -> list[str]:
    """Key expressions ``identity`` may put on, as seen by the peer holding the ACL in
    ``acl_config_file`` (its ingress ``put`` rules).

    ``identity`` is an :class:`Identity` (from :func:`describe`) or a bare user name /
    certificate common name. With the ACL disabled, or ``default_permission: "allow"``,
    the answer is ``["**"]`` (anything not explicitly denied: see :func:`report`).
    Explicit deny rules win over allow rules in Zenoh, so keys they cover are removed.
    """
    acl, allow, deny = _put_rules(acl_config_file, identity)
    if not acl.get("enabled") or acl.get("default_permission") == "allow":
        return ["**"]
    return [ke for ke in allow if ke not in deny]


def report(config_file: str, acl_file: str | None = None) -> list[str]:
    """Printable lines for ``strata doctor --zenoh-config FILE [--acl FILE]``: who
    ``config_file`` runs as and, per ``acl_file`` (default: ``config_file`` itself if it
    holds an ACL), what that identity may publish. Raises :class:`ConfigError`."""
    ident = describe(config_file)
    lines = [f"zenoh config: {config_file}"]
    proofs = []
    if ident.user:
        proofs.append(
            f"user {ident.user!r} (password {'set' if ident.has_password else 'MISSING'})"
        )
    if ident.cert_common_name:
        proofs.append(f"certificate CN {ident.cert_common_name!r}{' (mTLS)' if ident.mtls else ''}")
    lines.append(f"  identity: {', '.join(proofs) if proofs else 'anonymous (no credentials)'}")
    if ident.dictionary_file:
        lines.append(
            f"  accepts connections from: {', '.join(ident.accepts_users) or 'nobody'}"
            f" ({ident.dictionary_file})"
        )
    lines.append(
        f"  listen: {', '.join(ident.listen) or '-'}; connect: {', '.join(ident.connect) or '-'}"
    )
    lines.append(
        "  access control in this config: "
        + (f"ENABLED (default {ident.default_permission})" if ident.acl_enabled else "off")
    )
    for p in ident.problems:
        lines.append(f"  WARNING: {p}")
    acl_path = acl_file or (config_file if ident.acl_enabled else None)
    if acl_path is None:
        lines.append("  may put on: not known (pass --acl with the hal's config)")
        return lines
    acl, allow, deny = _put_rules(acl_path, ident)
    who = ident.name
    if not acl.get("enabled"):
        lines.append(
            f"  per {acl_path}: access control is OFF: its peer accepts puts from {who} on any key"
        )
    elif acl.get("default_permission") == "allow":
        lines.append(
            f"  per {acl_path}: its peer accepts puts from {who} on any key"
            + (f" except {', '.join(deny)}" if deny else "")
        )
    else:
        keys = [ke for ke in allow if ke not in deny]
        lines.append(
            f"  per {acl_path}: its peer accepts puts from {who} on: {', '.join(keys) or 'nothing'}"
        )
    if acl_file:
        lines += paths(config_file, acl_file)
    return lines


#: what moves the robot, and how it is sent: (key under strata/<robot>/, Zenoh message)
ACTUATION = (
    ("wheels/command", "put"),
    ("wheels/rearm", "query"),
    ("wheels/stop", "query"),
    ("sim/place", "query"),
)


def _allowed(acl: dict[str, Any], ident: Identity, key: str, message: str) -> bool:
    """Would the peer holding ``acl`` accept ``message`` on concrete ``key`` (ingress)
    from ``ident``? Deny rules win, then allow rules, then the default."""
    if not acl.get("enabled"):
        return True
    rules = {r["id"]: r for r in acl.get("rules") or []}
    subjects = {s["id"]: s for s in acl.get("subjects") or []}
    matched = {
        sid
        for sid, s in subjects.items()
        if _subject_matches(s, ident.user, ident.cert_common_name)
    }
    target = zenoh.KeyExpr(key)
    verdicts = set()
    for policy in acl.get("policies") or []:
        if not matched.intersection(policy.get("subjects") or []):
            continue
        for rid in policy.get("rules") or []:
            rule = rules.get(rid) or {}
            if message not in rule.get("messages", []):
                continue
            if "ingress" not in (rule.get("flows") or ["ingress", "egress"]):
                continue
            if any(zenoh.KeyExpr(ke).intersects(target) for ke in rule.get("key_exprs") or []):
                verdicts.add(rule.get("permission"))
    if "deny" in verdicts:
        return False
    if "allow" in verdicts:
        return True
    return acl.get("default_permission") == "allow"


def _accepts(peer: Identity, ident: Identity) -> bool:
    """Does ``peer`` take links from ``ident``: its dictionary lists the user, or (mTLS)
    it listens with a CA that signed ``ident``'s certificate (assumed: same CA)."""
    if ident.user and ident.user in peer.accepts_users:
        return True
    return bool(peer.listen and peer.mtls and ident.cert_common_name)


def paths(config_file: str, acl_file: str, robot: str = "r0") -> list[str]:
    """What ``config_file``'s identity reaches at the hal (``acl_file``) on every
    actuation key: directly, and relayed by every peer in the hal config's folder that
    accepts its links (a relay forwards what its own ACL lets in, and the hal then
    judges the relay's identity). The hal's signature check (:mod:`controller.signing`)
    applies on every path: a key file with the role's key is needed as well."""
    from controller.signing import MAY_SEND

    me = describe(config_file)
    hal_cfg = _load(acl_file)
    hal_acl = _get(hal_cfg, "access_control") or {}
    hal = describe(acl_file)
    relays = []
    for f in sorted(Path(acl_file).parent.glob("*.json5")):
        if f.resolve() in (Path(acl_file).resolve(), Path(config_file).resolve()):
            continue
        try:
            peer = describe(str(f))
        except ConfigError:
            continue
        if peer.name in (me.name, hal.name) or not _accepts(peer, me):
            continue
        if not _accepts(hal, peer):
            continue
        relays.append((peer, _get(_load(str(f)), "access_control") or {}))
    lines = [f"  paths to the robot for {me.name} (per the configs in {Path(acl_file).parent}):"]
    for topic, message in ACTUATION:
        key = f"strata/{robot}/{topic}"
        routes = []
        if _allowed(hal_acl, me, key, message):
            routes.append("directly")
        for peer, acl in relays:
            if _allowed(acl, me, key, message) and _allowed(hal_acl, peer, key, message):
                routes.append(f"relayed by {peer.name}")
        roles = ", ".join(sorted(MAY_SEND.get(topic, ())))
        verdict = (
            f"reaches the hal {' and '.join(routes)}; acted on only if signed with a {roles} key"
            if routes
            else "no path (refused by every ACL on the way)"
        )
        lines.append(f"    {message} {topic}: {verdict}")
    return lines
