"""``strata node NAME``: run one peer in this process (``strata run`` spawns these).

The learner peer's flags are defined here; :func:`learner_options` turns them into the
peer's :class:`~controller.peers.learner_peer.LearnerOptions`, whose fields are the
flags' ``dest`` names.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from controller.commands._common import bus_args, config_args, count, index, load_cfg, seconds
from hal.errors import StrataError

NODES = ("hal", "vision", "explorer", "learner", "recorder", "view")


def learner_options(args: argparse.Namespace) -> Any:
    """The learner peer's options from the parsed ``strata node learner`` flags."""
    from controller.peers.learner_peer import LearnerOptions

    return LearnerOptions(
        **{f.name: getattr(args, f.name) for f in dataclasses.fields(LearnerOptions)}
    )


def robots_of(args: argparse.Namespace, cfg: Any) -> list[str]:
    """``--robots r0,r1,...`` (the learner and the recorder serving several robots), or
    the config's one robot."""
    ids = [r.strip() for r in (args.robots or "").split(",") if r.strip()]
    if len(set(ids)) != len(ids):
        raise StrataError(f"--robots names a robot twice: {args.robots}")
    return ids or [str(cfg.robot.id)]


def cmd_node(args: argparse.Namespace) -> int:
    from controller.bus import bus_from_args

    cfg = load_cfg(args)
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

        return learner_peer.run(cfg, bus, learner_options(args), robots=robots_of(args, cfg))
    if args.name == "recorder":
        from controller.peers import recorder_peer

        if not args.out:
            raise StrataError("the recorder needs --out FILE.mcap")
        return recorder_peer.run(cfg, bus, out=args.out, robots=robots_of(args, cfg))
    if args.name == "view":
        from controller.peers import view_peer

        return view_peer.run(cfg, bus, host=args.view_host, port=args.view_port)
    raise StrataError(f"unknown node {args.name!r}; known: {', '.join(NODES)}")


def learner_arguments(p: argparse.ArgumentParser) -> None:
    """The learner's flags on the ``strata node`` sub-parser."""
    from controller.peers.learner_parts import MODES

    g = p.add_argument_group("learner")
    g.add_argument(
        "--mode",
        choices=MODES,
        default="explore",
        help="learner: explore, refine (layer 0 built: its modules at random, more bottom data), task or build",
    )
    g.add_argument(
        "--level",
        type=index,
        default=0,
        help="learner explore: the layer to gather experience for (0: random torques)",
    )
    g.add_argument("--hierarchy", help="learner: the hierarchy file (.npz) to load and save")
    g.add_argument("--data-out", help="learner explore: write the gathered transitions here (.npz)")
    g.add_argument(
        "--build-level", type=index, help="learner: build this layer before the first tick"
    )
    g.add_argument("--build-data", help="learner: transitions (.npz) to build --build-level from")
    g.add_argument(
        "--max-passes", type=count, default=5, help="learner: self-distribution passes (default 5)"
    )
    g.add_argument(
        "--targets",
        help="learner task: targets file (default: the robot's, where strata target record saves)",
    )
    g.add_argument(
        "--target", default="front", help="learner task: the target's name (default front)"
    )
    g.add_argument(
        "--start", help="learner task: start pose x,y,yaw (m, m, rad) placed via sim/place"
    )
    g.add_argument(
        "--wait-recorder",
        action="store_true",
        help="learner: wait (up to 10 s) for the recorder before publishing anything",
    )
    g.add_argument(
        "--vision-timeout",
        type=seconds,
        default=1.0,
        help="learner: no vision for this long (s, wall): command zero torques",
    )
    g.add_argument(
        "--explore-seed",
        type=int,
        help="learner explore --level >= 1 or refine: the seed the modules to run are drawn with "
        "(default: the hierarchy's; give each run of several its own)",
    )
    g.add_argument(
        "--goal-lost-s",
        type=float,
        default=5.0,
        help="learner task: no camera sees the goal for this long (s, robot time): stop the "
        "task, zero torques (default 5; 0: never)",
    )


def register(sub: Any) -> None:
    n = sub.add_parser("node", help="run one peer in this process")
    n.add_argument("name", choices=NODES)
    config_args(n)
    bus_args(n)
    n.add_argument("--run-config", help="the merged config as JSON (written by strata run)")
    n.add_argument("--ticks", type=count, help="hal: stop after this many ticks")
    n.add_argument(
        "--wait-for", help="hal: comma-separated peers to wait for before the first tick"
    )
    n.add_argument("--out", help="recorder: the MCAP file to write")
    n.add_argument(
        "--robots",
        metavar="R0,R1,...",
        help="learner, recorder: serve these robots (comma-separated ids; default the config's)",
    )
    from controller.commands.view import view_arguments

    view_arguments(n, prefix="view-")
    learner_arguments(n)
    n.set_defaults(func=cmd_node)
