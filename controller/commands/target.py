"""``strata target record|list|show|delete``: target states read from the live vision
with the robot placed by hand at the target (:mod:`controller.targets`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from controller.config import StrataConfig

import argparse
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any

from controller.commands._common import bus_args, config_args, load_cfg, running_bus
from controller.messages import CAMERAS
from hal.errors import StrataError


def _store(args: argparse.Namespace, cfg: StrataConfig) -> Any:
    from controller.targets import TargetStore, default_targets_path

    return TargetStore(Path(args.targets) if args.targets else default_targets_path(cfg.robot.id))


def cmd_record(args: argparse.Namespace) -> int:
    from controller.bus import Node
    from controller.targets import TargetError, check_name, steady_target
    from controller.task import Features

    cfg = load_cfg(args)
    check_name(args.name)
    store = _store(args, cfg)
    if not args.replace and any(d.get("name") == args.name for d in store.records()):
        raise TargetError(
            f"target {args.name!r} already in {store.path}; pass --replace to record it again"
        )
    if not args.seconds > 0 or not args.wait > 0:
        raise StrataError("--seconds and --wait must be > 0")
    bus = running_bus(cfg, args)
    frames: list[Features] = []
    pose: list[tuple[float, float, float]] = []
    first, lock = threading.Event(), threading.Lock()
    collecting = threading.Event()

    def on_vision(msg: Any, seq: int, stamp_ns: int) -> None:
        first.set()
        if collecting.is_set():
            with lock:
                frames.append(Features.from_message(msg))

    def on_pose(msg: Any, seq: int, stamp_ns: int) -> None:
        if collecting.is_set():
            with lock:
                pose.append((msg.robot.x, msg.robot.y, msg.robot.yaw))

    with Node("target", cfg.robot.id, bus) as node:
        node.subscribe("vision/goal", on_vision)
        node.subscribe("sim/pose", on_pose)  # the simulator's ground truth, for reports
        if not first.wait(args.wait):
            raise TargetError(
                f"no vision on the bus: nothing on {node.key('vision/goal')} in {args.wait:g} s "
                "(are the hal and vision peers running? strata doctor)"
            )
        print(
            f"strata target: reading the vision for {args.seconds:g} s; keep the robot still",
            file=sys.stderr,
        )
        collecting.set()
        time.sleep(args.seconds)
        collecting.clear()
        with lock:
            got, poses = list(frames), list(pose)
    rec = steady_target(
        args.name,
        got,
        seconds=args.seconds,
        steady_tol=args.steady_tol,
        pose=poses[len(poses) // 2] if poses else None,
    )
    store.add(rec.to_dict(), replace=args.replace)
    print(f"target {args.name}: {_describe(rec.to_dict())} ({rec.frames} frames)", file=sys.stderr)
    print(store.path)
    return 0


def _describe(d: dict[str, Any]) -> str:
    parts = []
    f = d["features"]
    for cam in CAMERAS:
        uv = f.get(cam)
        parts.append(f"{cam} " + ("not seen" if uv is None else f"u {uv[0]:.3f} v {uv[1]:.3f}"))
    if f.get("omni_area") is not None:
        parts.append(f"omni area {f['omni_area']:.0f} px")
    return ", ".join(parts)


def cmd_list(args: argparse.Namespace) -> int:
    store = _store(args, load_cfg(args))
    recs = store.records()
    if not recs:
        print(f"no targets in {store.path}", file=sys.stderr)
    for d in recs:
        when = (d.get("recorded") or {}).get("at", "")
        print(f"{d['name']}\t{_describe(d)}" + (f"\t{when}" if when else ""))
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    store = _store(args, load_cfg(args))
    print(json.dumps(store.get(args.name), indent=2))
    return 0


def cmd_delete(args: argparse.Namespace) -> int:
    store = _store(args, load_cfg(args))
    store.delete(args.name)
    print(f"deleted target {args.name} from {store.path}", file=sys.stderr)
    return 0


def register(sub: Any) -> None:
    from controller.targets import STEADY_TOL

    t = sub.add_parser("target", help="record, list, show and delete target states")
    tsub = t.add_subparsers(dest="target_cmd", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        config_args(p)
        p.add_argument(
            "--targets",
            metavar="FILE",
            help="the targets file (default $XDG_DATA_HOME/strata/targets-<robot>.json)",
        )

    r = tsub.add_parser(
        "record", help="save what the vision sees now (the robot placed at the target) as NAME"
    )
    common(r)
    bus_args(r)
    r.add_argument("name", metavar="NAME")
    r.add_argument(
        "--seconds", type=float, default=2.0, help="how long to read the vision, s (default 2)"
    )
    r.add_argument(
        "--wait", type=float, default=3.0, help="how long to wait for vision at all, s (default 3)"
    )
    r.add_argument(
        "--steady-tol",
        type=float,
        default=STEADY_TOL,
        help=f"largest centroid spread over the window, image fraction (default {STEADY_TOL:g})",
    )
    r.add_argument("--replace", action="store_true", help="overwrite a target of that name")
    r.set_defaults(func=cmd_record)
    for name, func, what in (
        ("list", cmd_list, "the saved targets"),
        ("show", cmd_show, "one saved target as JSON"),
        ("delete", cmd_delete, "forget a saved target"),
    ):
        p = tsub.add_parser(name, help=what)
        common(p)
        if name != "list":
            p.add_argument("name", metavar="NAME")
        p.set_defaults(func=func)
