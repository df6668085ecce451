"""``strata doctor``: is the bus reachable, which peers are alive, what each publishes
and how fast. The first thing to run when something is quiet."""

from __future__ import annotations

import json
import sys
import threading
import time
from collections import defaultdict
from dataclasses import dataclass
from typing import Any

from controller import messages
from controller.bus import BusOptions, Node, bus_from_args
from controller.config import StrataConfig
from controller.run import bus_file

#: which peer publishes a topic by convention (for the report only)
TOPIC_OWNER = {
    "camera/wide/image": "hal",
    "camera/omni/image": "hal",
    "wheels/state": "hal",
    "sim/pose": "hal",
    "clock": "hal",
    "vision/goal": "vision",
    "wheels/command": "explorer / learner",
    "learner/activations": "learner",
    "learner/events": "learner",
}


@dataclass(frozen=True)
class DoctorOptions:
    """Where to look and for how long (``strata doctor``'s flags)."""

    connect: str | None = None  # comma-separated Zenoh endpoints; None: strata run's bus file
    zenoh_config: str | None = None  # a Zenoh json5 config file instead
    acl: str | None = None  # with zenoh_config: the ACL config to check this identity against
    seconds: float = 2.0  # how long to listen to the traffic, s


def endpoints(
    cfg: StrataConfig, connect: str | None = None, zenoh_config: str | None = None
) -> BusOptions | None:
    """The bus of a running strata: ``connect`` / ``zenoh_config`` if given, else the
    endpoints ``strata run`` left in its bus file; None if there is neither."""
    bus = bus_from_args(None, connect, zenoh_config)
    if bus.connect or bus.config_file:
        return bus
    bf = bus_file(cfg.robot.id)
    try:
        info = json.loads(bf.read_text())
    except (OSError, ValueError):
        return None
    return BusOptions([], list(info.get("endpoints", [])))


def doctor(cfg: StrataConfig, opts: DoctorOptions, out: Any = None) -> int:
    """Print the report to ``out`` (default stdout); 0 if the bus was reached, else 1."""
    out = out or sys.stdout
    robot = cfg.robot.id
    if opts.zenoh_config:
        from controller.security import report

        for line in report(opts.zenoh_config, opts.acl):
            print(line, file=out)
    bus = endpoints(cfg, opts.connect, opts.zenoh_config)
    if bus is None:
        print(
            f"no running strata found for robot {robot!r} (no {bus_file(robot)});\n"
            "pass --connect tcp/HOST:PORT (a peer's listen endpoint) or --zenoh-config FILE",
            file=out,
        )
        return 1
    print(f"bus: connecting to {', '.join(bus.connect) or bus.config_file}", file=out)
    node = Node("doctor", robot, bus)
    counts: dict[str, int] = defaultdict(int)
    nbytes: dict[str, int] = defaultdict(int)
    last_seq: dict[str, int] = {}
    lock = threading.Lock()
    with node:
        deadline = time.monotonic() + 3.0
        peers: list[Any] = []
        while time.monotonic() < deadline:
            peers = list(node.session.info.peers_zid())
            if peers:
                break
            time.sleep(0.1)
        if not peers:
            print("bus: UNREACHABLE: no Zenoh peer answered within 3 s", file=out)
            return 1
        print(f"bus: reachable, {len(peers)} Zenoh peer(s) connected", file=out)

        def on_sample(sample: Any) -> None:
            k = str(sample.key_expr)
            with lock:
                counts[k] += 1
                nbytes[k] += len(sample.payload.to_bytes())
                att = sample.attachment
                if att is not None:
                    try:
                        last_seq[k] = messages.unpack_envelope(att.to_bytes())[0]
                    except messages.MessageError:
                        pass

        node.subscribe_raw("strata/**", on_sample)
        alive: list[str] = []
        for reply in node.session.liveliness().get("strata/*/alive/*", timeout=1.0):
            ok = getattr(reply, "ok", None)
            if ok is not None:
                alive.append(str(ok.key_expr))
        print("alive peers (liveliness):", file=out)
        for k in sorted(alive):
            print(f"  {k.split('/')[1]:>6}  {k.split('/')[-1]}", file=out)
        if not alive:
            print("  none", file=out)
        time.sleep(max(0.1, float(opts.seconds)))
        dur = float(opts.seconds)
        with lock:
            rows = sorted(counts.items())
        print(f"publishing (over {dur:.1f} s):", file=out)
        print(
            f"  {'key expression':<36} {'by':<18} {'msgs':>7} {'Hz':>8} {'kB/s':>9} {'last seq':>9}",
            file=out,
        )
        for k, n in rows:
            parsed = messages.split_key(k)
            owner = TOPIC_OWNER.get(parsed[1], "?") if parsed else "?"
            print(
                f"  {k:<36} {owner:<18} {n:>7} {n / dur:>8.1f} {nbytes[k] / dur / 1e3:>9.1f} "
                f"{last_seq.get(k, -1):>9}",
                file=out,
            )
        if not rows:
            print("  nothing was published", file=out)
    return 0
