"""What every ``strata`` command shares: the one logging set-up, the config and bus flags,
and loading the run's config from them."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from controller.config import StrataConfig


def setup_logging(verbose: int, name: str = "strata") -> None:
    """Log to stderr: warnings by default, ``-v`` info, ``-vv`` debug. ``name`` heads
    each line (a peer's name under ``strata node``, so interleaved peer logs read apart)."""
    level = logging.DEBUG if verbose > 1 else logging.INFO if verbose == 1 else logging.WARNING
    logging.basicConfig(
        level=level,
        stream=sys.stderr,
        format=f"%(asctime)s {name} %(levelname)s %(name)s: %(message)s",
    )


def config_args(p: argparse.ArgumentParser) -> None:
    """``--config``, ``--seed``, ``--robot``: read by :func:`load_cfg`."""
    p.add_argument("--config", help="a TOML file merged over the defaults (controller/strata.toml)")
    p.add_argument("--seed", type=int, help="random seed (default: the config's, 0)")
    p.add_argument("--robot", help="robot id in the key expressions (default r0)")


def bus_args(p: argparse.ArgumentParser) -> None:
    """``--listen``, ``--connect``, ``--zenoh-config``."""
    p.add_argument("--listen", help="comma-separated Zenoh endpoints to listen on")
    p.add_argument("--connect", help="comma-separated Zenoh endpoints to connect to")
    p.add_argument(
        "--zenoh-config", help="a Zenoh json5 config file (replaces the loopback default)"
    )


def load_cfg(args: argparse.Namespace) -> StrataConfig:
    """The run's config: ``--run-config`` (the merged JSON ``strata run`` hands its peers)
    or the defaults with ``--config`` and ``--seed``; ``--robot`` over either."""
    from controller.config import StrataConfig, load_config

    if getattr(args, "run_config", None):
        cfg = StrataConfig.from_dict(json.loads(Path(args.run_config).read_text()))
    else:
        cfg = load_config(args.config, seed=args.seed)
    if getattr(args, "robot", None):
        cfg.robot.id = args.robot
    return cfg


def csv(s: str) -> list[str]:
    """``"a, b,,c"`` -> ``["a", "b", "c"]``."""
    return [x.strip() for x in s.split(",") if x.strip()]
