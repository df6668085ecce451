"""What every ``strata`` command shares: the one logging set-up, the config and bus flags,
and loading the run's config from them."""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from controller.config import StrataConfig

#: every command's exit codes: done, failed, a usage or config error, stopped by Ctrl-C
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


def error_exit_code(exc: BaseException) -> int:
    """The exit code of an error: 1 (failed) for a file that is there but damaged or
    unfinished, 2 (usage) for anything the command line or a config got wrong (a bad
    option or value, an unknown config key, a file that is not there or not readable)."""
    from controller.mcaplog.errors import LogFormatError

    return EXIT_FAILED if isinstance(exc, LogFormatError) else EXIT_USAGE


def setup_logging(verbose: int, name: str = "strata") -> None:
    """Log to stderr: warnings by default, ``-v`` info, ``-vv`` debug. ``name`` heads
    each line (a peer's name under ``strata node``, so interleaved peer logs read apart)."""
    level = logging.DEBUG if verbose > 1 else logging.INFO if verbose == 1 else logging.WARNING
    logging.basicConfig(
        level=level,
        stream=sys.stderr,
        format=f"%(asctime)s {name} %(levelname)s %(name)s: %(message)s",
    )


# -- argument types: a bad value is argparse's one-line usage error, exit 2 ------------------


def _number(text: str, kind: type, what: str, ok: Any) -> Any:
    try:
        v = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None
    if kind is float and not math.isfinite(v) or not ok(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not {what}")
    return v


def seconds(text: str) -> float:
    """A duration > 0, seconds."""
    return _number(text, float, "a duration > 0 (seconds)", lambda v: v > 0)


def seconds_or_zero(text: str) -> float:
    """A duration >= 0, seconds."""
    return _number(text, float, "a duration >= 0 (seconds)", lambda v: v >= 0)


def minutes(text: str) -> float:
    """A duration > 0, minutes."""
    return _number(text, float, "a duration > 0 (minutes)", lambda v: v > 0)


def minutes_or_zero(text: str) -> float:
    """A duration >= 0, minutes."""
    return _number(text, float, "a duration >= 0 (minutes)", lambda v: v >= 0)


def positive(text: str) -> float:
    """A finite number > 0."""
    return _number(text, float, "a number > 0", lambda v: v > 0)


def count(text: str) -> int:
    """A whole number >= 1."""
    return _number(text, int, "a whole number >= 1", lambda v: v >= 1)


def index(text: str) -> int:
    """A whole number >= 0 (a layer)."""
    return _number(text, int, "a whole number >= 0", lambda v: v >= 0)


def port(text: str) -> int:
    """A TCP port: 0 (any free one) to 65535."""
    return _number(text, int, "a TCP port (0-65535)", lambda v: 0 <= v <= 65535)


def seed(text: str) -> int:
    """A random seed: a whole number in [0, 2**32)."""
    return _number(text, int, "a seed (a whole number in [0, 2**32))", lambda v: 0 <= v < 2**32)


def config_args(p: argparse.ArgumentParser) -> None:
    """``--config``, ``--seed``, ``--robot``: read by :func:`load_cfg`."""
    p.add_argument("--config", help="a TOML file merged over the defaults (controller/strata.toml)")
    p.add_argument("--seed", type=seed, help="random seed, >= 0 (default: the config's, 0)")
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


def running_bus(cfg: StrataConfig, args: argparse.Namespace) -> Any:
    """The bus of a running strata (``--connect`` / ``--zenoh-config``, else this
    machine's ``strata run`` by its bus file); one line and exit 2 if there is none."""
    from controller.doctor import endpoints
    from hal.errors import StrataError

    bus = endpoints(cfg, args.connect, args.zenoh_config)
    if bus is None:
        raise StrataError(
            "no running strata found; pass --connect tcp/HOST:PORT or --zenoh-config FILE"
        )
    return bus
