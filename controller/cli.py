"""The ``strata`` command line."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

from hal.errors import StrataError

log = logging.getLogger("strata")

NODES = ("hal", "vision", "explorer", "learner", "recorder")


def _setup_logging(verbose: int, name: str = "strata") -> None:
    level = logging.DEBUG if verbose > 1 else logging.INFO if verbose == 1 else logging.WARNING
    logging.basicConfig(
        level=level,
        stream=sys.stderr,
        format=f"%(asctime)s {name} %(levelname)s %(name)s: %(message)s",
    )


def _config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="a TOML file merged over the defaults (controller/strata.toml)")
    p.add_argument("--seed", type=int, help="random seed (default: the config's, 0)")
    p.add_argument("--robot", help="robot id in the key expressions (default r0)")


def _bus_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", help="comma-separated Zenoh endpoints to listen on")
    p.add_argument("--connect", help="comma-separated Zenoh endpoints to connect to")
    p.add_argument(
        "--zenoh-config", help="a Zenoh json5 config file (replaces the loopback default)"
    )


def _load_cfg(args: argparse.Namespace) -> dict[str, Any]:
    from controller.config import load_config

    if getattr(args, "run_config", None):
        cfg = json.loads(Path(args.run_config).read_text())
    else:
        cfg = load_config(args.config, seed=args.seed)
    if getattr(args, "robot", None):
        cfg["robot"]["id"] = args.robot
    return cfg


def cmd_node(args: argparse.Namespace) -> int:
    from controller.bus import bus_from_args

    _setup_logging(max(args.verbose, 1), args.name)
    cfg = _load_cfg(args)
    bus = bus_from_args(args.listen, args.connect, args.zenoh_config)
    if args.name == "hal":
        from controller.peers import hal_peer

        waits = [w for w in (args.wait_for or "").split(",") if w]
        return hal_peer.run(cfg, bus, ticks=args.ticks, wait_for=waits)
    if args.name == "vision":
        from controller.peers import vision_peer

        return vision_peer.run(cfg, bus)
    if args.name == "explorer":
        from controller.peers import explorer_peer

        return explorer_peer.run(cfg, bus)
    if args.name == "learner":
        from controller.peers import learner_peer

        opts = learner_peer.LearnerOptions(
            **{f: getattr(args, f) for f in learner_peer.LearnerOptions.__dataclass_fields__}
        )
        return learner_peer.run(cfg, bus, opts)
    if args.name == "recorder":
        from controller.peers import recorder_peer

        if not args.out:
            raise StrataError("the recorder needs --out FILE.mcap")
        return recorder_peer.run(cfg, bus, out=args.out)
    raise StrataError(f"unknown node {args.name!r}; known: {', '.join(NODES)}")


def cmd_run(args: argparse.Namespace) -> int:
    from controller.run import run_stack

    _setup_logging(args.verbose)
    cfg = _load_cfg(args)
    cfg["hal"]["backend"] = args.backend
    if args.backend == "can":
        cfg["can"]["interface"] = args.can_interface
        if args.can_channel:
            cfg["can"]["channel"] = args.can_channel
        if args.can_interface == "virtual":
            cfg["can"]["emulate"] = True
    record = Path(args.record) if args.record else None
    print(
        f"strata run: backend {args.backend}, seed {cfg['seed']}, robot {cfg['robot']['id']}, "
        f"{args.explore:g} s of robot time"
        + (f", config {args.config}" if args.config else ", default config"),
        file=sys.stderr,
    )
    res = run_stack(cfg, seconds=args.explore, record=record, progress=not args.quiet)
    print(
        f"{res.ticks} ticks in {res.wall_s:.1f} s wall, start-up included "
        f"({res.steady_ticks_per_s:.0f} ticks/s once running); peer logs in {res.log_dir}",
        file=sys.stderr,
    )
    if record:
        print(f"log: {record}")
    if not res.ok:
        print(f"strata run: a peer failed: {res.exit_codes}", file=sys.stderr)
        return 1
    return 0


def cmd_doctor(args: argparse.Namespace) -> int:
    from controller.doctor import doctor

    _setup_logging(args.verbose)
    cfg = _load_cfg(args)
    return doctor(cfg, args)


def cmd_rearm(args: argparse.Namespace) -> int:
    """Ask the hal peer to clear its drive's faults (a user action, nothing restarts)."""
    import json as _json

    from controller.bus import Node
    from controller.doctor import _endpoints

    _setup_logging(args.verbose)
    cfg = _load_cfg(args)
    bus = _endpoints(cfg, args)
    if bus is None:
        raise StrataError(
            "no running strata found; pass --connect tcp/HOST:PORT or --zenoh-config FILE"
        )
    with Node("rearm", cfg["robot"]["id"], bus) as node:
        for reply in node.session.get(node.key("wheels/rearm"), timeout=args.timeout):
            ok = getattr(reply, "ok", None)
            if ok is None:
                continue
            answer = _json.loads(ok.payload.to_bytes())
            print(
                f"drive: {answer['health']}"
                + (f", fault: {answer['fault']}" if answer["fault"] else "")
                + (f"; rearm failed: {answer['error']}" if answer["error"] else "")
            )
            return 0 if not answer["error"] and answer["health"] == "ready" else 1
    print(
        f"no hal peer answered on {node.key('wheels/rearm')} within {args.timeout:g} s",
        file=sys.stderr,
    )
    return 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="strata", description=__doc__ or "")
    p.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)"
    )
    sub = p.add_subparsers(dest="cmd", required=True)

    r = sub.add_parser("run", help="start the peers, run for a while, stop them, keep the log")
    _config_args(r)
    r.add_argument("--backend", choices=["sim", "can"], default="sim")
    r.add_argument(
        "--explore",
        type=float,
        default=30.0,
        metavar="SECONDS",
        help="robot time to run the random explorer, s (default 30)",
    )
    r.add_argument("--record", metavar="FILE.mcap", help="log every message to this MCAP file")
    r.add_argument(
        "--can-interface",
        default="socketcan",
        help="python-can interface for --backend can (virtual: with an emulated ODrive)",
    )
    r.add_argument("--can-channel", help="CAN channel (default from config: can0)")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)

    n = sub.add_parser("node", help="run one peer in this process")
    n.add_argument("name", choices=NODES)
    _config_args(n)
    _bus_args(n)
    n.add_argument("--run-config", help="the merged config as JSON (written by strata run)")
    n.add_argument("--ticks", type=int, help="hal: stop after this many ticks")
    n.add_argument(
        "--wait-for", help="hal: comma-separated peers to wait for before the first tick"
    )
    n.add_argument("--out", help="recorder: the MCAP file to write")
    # the learner's flags, one per LearnerOptions field, until controller/commands/ has them
    from dataclasses import fields

    from controller.peers.learner_peer import LearnerOptions

    for f in fields(LearnerOptions):
        typ = {"int": int, "float": float}.get(str(f.type).split(" |")[0], str)
        kw = {"action": "store_true"} if f.type == "bool" else {"type": typ, "default": f.default}
        n.add_argument("--" + f.name.replace("_", "-"), **kw)  # type: ignore[arg-type]
    n.set_defaults(func=cmd_node)

    d = sub.add_parser("doctor", help="which peers are alive, what they publish and how fast")
    _config_args(d)
    _bus_args(d)
    d.add_argument("--seconds", type=float, default=2.0, help="how long to listen (default 2)")
    d.add_argument(
        "--acl",
        help="with --zenoh-config: the ACL config (e.g. the hal's) to check "
        "what this identity may publish",
    )
    d.set_defaults(func=cmd_doctor)

    ra = sub.add_parser("rearm", help="clear the wheel drive's faults (after fixing their cause)")
    _config_args(ra)
    _bus_args(ra)
    ra.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the hal peer")
    ra.set_defaults(func=cmd_rearm)

    # Commands that live with their feature: each module has register(subparsers).
    import importlib

    for mod in ("controller.demo.cli", "controller.evaluate", "controller.train"):
        try:
            importlib.import_module(mod).register(sub)
        except ModuleNotFoundError as exc:  # a feature not in this checkout yet
            if exc.name is None or not mod.startswith(exc.name):
                raise

    lg = sub.add_parser("log", help="MCAP log tools")
    try:
        from controller.mcaplog import cli as mcaplog_cli
    except ImportError:  # pragma: no cover - the log tools are part of the package
        mcaplog_cli = None
    if mcaplog_cli is not None:
        mcaplog_cli.register(lg.add_subparsers(dest="log_cmd", required=True))
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except StrataError as exc:
        print(f"strata: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("strata: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
