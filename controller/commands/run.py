"""``strata run``: start the peers, run for a while, stop them, keep the log."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from controller.commands._common import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    config_args,
    load_cfg,
    seconds,
)
from hal.errors import StrataError


def controller_of(args: argparse.Namespace) -> tuple[str, list[str]]:
    """The random explorer (the default), or the learner peer and its flags: exploring
    an upper layer (``--level L``) or running the task (``--task NAME``)."""
    if args.task is None and args.level == 0:
        return "explorer", []
    if not args.hierarchy:
        raise StrataError("--level L >= 1 and --task need --hierarchy FILE.npz")
    cargs = ["--hierarchy", args.hierarchy, *(["--wait-recorder"] if args.record else [])]
    if args.task is not None:
        cargs += ["--mode", "task", "--target", args.task, "--goal-lost-s", str(args.goal_lost_s)]
        if args.targets:
            cargs += ["--targets", args.targets]
    else:
        cargs += ["--mode", "explore", "--level", str(args.level)]
        if args.seed is not None:  # each run of several draws its own modules
            cargs += ["--explore-seed", str(args.seed)]
    return "learner", cargs


if TYPE_CHECKING:
    from controller.config import StrataConfig


def run_config(args: argparse.Namespace) -> StrataConfig:
    """The config with the flags that were given over it: ``--backend``,
    ``--can-interface`` (``virtual`` also starts the emulated ODrive) and
    ``--can-channel``; a flag not given leaves the config's value (a file's
    ``hal.backend = "can"`` is not replaced by a default)."""
    cfg = load_cfg(args)
    if args.backend is not None:
        cfg.hal.backend = args.backend
    if args.can_interface is not None:
        cfg.can.interface = args.can_interface
        if args.can_interface == "virtual":
            cfg.can.emulate = True
    if args.can_channel is not None:
        cfg.can.channel = args.can_channel
    return cfg


def cmd_run(args: argparse.Namespace) -> int:
    from controller.fleet import check_robots, robot_ids
    from controller.run import run_stack

    check_robots(args.robots)
    cfg = run_config(args)
    if args.robots > 1 and cfg.hal.backend != "sim":
        raise StrataError(
            "--robots N > 1 runs simulated robots (--backend sim); several real robots on one "
            "CAN bus are several hal processes, one per robot id (docs/deploy.md)"
        )
    if args.robots > 1 and args.task is not None:
        raise StrataError("--task runs one robot; --robots N > 1 explores (random or --level L)")
    record = Path(args.record) if args.record else None
    ids = robot_ids(args.robots, cfg.robot.id)
    print(
        f"strata run: backend {cfg.hal.backend}, seed {cfg.seed}, "
        + (f"robot {cfg.robot.id}, " if args.robots == 1 else f"robots {', '.join(ids)}, ")
        + f"{args.explore:g} s of robot time"
        + (" each" if args.robots > 1 else "")
        + (f", config {args.config}" if args.config else ", default config"),
        file=sys.stderr,
    )
    controller, cargs = controller_of(args)
    extra = None
    if args.view:
        extra = {"view": ["--view-port", str(args.view_port), "--view-host", args.view_host]}
        print(
            f"strata run: live view on ws://{args.view_host}:{args.view_port} "
            "(Foxglove: Open connection -> Foxglove WebSocket)",
            file=sys.stderr,
        )
    res = run_stack(
        cfg,
        seconds=args.explore,
        record=record,
        progress=not args.quiet,
        controller=controller,
        controller_args=cargs,
        extra_peers=extra,
        robots=args.robots,
    )
    if res.interrupted:  # Ctrl-C: run_stack stopped every peer, the recorder last
        done = ""
        if record and record.exists():
            done = (
                f"; log {record} finished"
                if _finished(record)
                else f"; log {record} unfinished: strata log recover {record} -o FIXED.mcap"
            )
        print(f"strata run: stopped by Ctrl-C at tick {res.ticks}{done}", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(
        f"{res.ticks} ticks in {res.wall_s:.1f} s wall, start-up included "
        f"({res.steady_ticks_per_s:.0f} ticks/s once running)"
        + (f"; peer logs in {res.log_dir}" if res.log_dir else ""),
        file=sys.stderr,
    )
    if args.robots > 1:
        for r, n in res.robots.items():
            rate = res.robot_ticks_per_s.get(r, float("nan"))
            lost = f"; lost: {res.lost[r]}" if r in res.lost else ""
            print(f"  {r}: {n} ticks ({rate:.0f} ticks/s once running){lost}", file=sys.stderr)
    if record:
        print(f"log: {record}")
    if not res.ok:
        failed = ", ".join(f"{n} (exit {c})" for n, c in res.exit_codes.items() if c != 0)
        print(f"strata run: failed: {failed}; peer logs kept in {res.log_dir}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def _finished(path: Path) -> bool:
    """Whether the MCAP file at ``path`` ends with its footer (its writer finished it)."""
    from controller.mcaplog._scan import open_log, read_footer
    from controller.mcaplog.errors import LogError

    try:
        f, size = open_log(path)
    except LogError:
        return False
    with f:
        return read_footer(f, size) is not None


def register(sub: Any) -> None:
    r = sub.add_parser("run", help="start the peers, run for a while, stop them, keep the log")
    config_args(r)
    r.add_argument(
        "--backend",
        choices=["sim", "can"],
        help="sim: the PyBullet simulator, logged in robot time; can: ODrive drives over CAN "
        "(with --can-interface virtual: an emulated ODrive), wall time (default from config: sim)",
    )
    r.add_argument(
        "--explore",
        type=seconds,
        default=30.0,
        metavar="SECONDS",
        help="robot time to run, s (default 30): the random explorer, or --level / --task",
    )
    r.add_argument(
        "--level",
        type=int,
        default=0,
        help="explore this layer with the learner over --hierarchy's layers below (default 0: "
        "random torques)",
    )
    r.add_argument("--task", metavar="TARGET", help="run the task to this saved target instead")
    r.add_argument("--hierarchy", metavar="H.npz", help="the hierarchy for --level >= 1 / --task")
    r.add_argument(
        "--targets", metavar="FILE", help="--task: the targets file (default: the robot's)"
    )
    r.add_argument(
        "--goal-lost-s",
        type=float,
        default=5.0,
        help="--task: stop when no camera sees the goal this long, s of robot time (default 5)",
    )
    r.add_argument("--record", metavar="FILE.mcap", help="log every message to this MCAP file")
    r.add_argument(
        "--robots",
        type=int,
        default=1,
        metavar="N",
        help="simulated robots r0 .. r(N-1), each its own world, seed and lockstep (default 1: "
        "the config's robot); the learner and the recorder serve them all; at most "
        "2 per usable core (docs/multi-robot.md)",
    )
    r.add_argument(
        "--can-interface",
        help="python-can interface for --backend can (default from config: socketcan; "
        "virtual: with an emulated ODrive)",
    )
    r.add_argument("--can-channel", help="CAN channel (default from config: can0)")
    r.add_argument(
        "--view",
        action="store_true",
        help="serve the run live to Foxglove (a WebSocket server in the run's mesh)",
    )
    from controller.commands.view import view_arguments

    view_arguments(r, prefix="view-")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)
