"""What hearing one flood sample costs a peer, in CPU: why a flood is cut in Rust.

One flooder process puts stale wheel commands into this process at ``--rate`` puts/s
(below what the receiver keeps up with, so every sample is heard); this process's CPU
time (user + system, all its threads) per put is printed for four receivers, one
after the other:

- ``nothing``: a subscriber into a Rust ring (Zenoh reads and routes every put, no
  Python);
- ``cap only``: the same behind Zenoh's per-link cap;
- ``callback``: a Python callback that only counts;
- ``node``: :meth:`controller.bus.Node.subscribe` with all its checks (the hal's);
- ``capped``: the same behind Zenoh's per-link cap (:func:`controller.bus.flood_caps`).

    python bench/flood_callbacks.py [--rate 20000] [--window 5]

CPU time is less sensitive to other processes than rates, but not immune (caches):
the load average is printed first.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import zenoh  # noqa: E402

from bench.flood import start_flooder  # noqa: E402
from controller import messages as m  # noqa: E402
from controller.bus import (  # noqa: E402
    DEFAULT_FLOOD_CAP_HZ,
    BusOptions,
    Node,
    flood_caps,
    free_port,
    loopback_endpoint,
    zenoh_config,
)


def cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def measure(mode: str, rate: float, window_s: float) -> dict[str, float]:
    end = loopback_endpoint(free_port())
    bus = BusOptions([end], [], "")
    heard = [0]
    node = None
    ring = None
    if mode in ("node", "capped"):
        os.environ["STRATA_FLOOD_CAP_HZ"] = str(DEFAULT_FLOOD_CAP_HZ if mode == "capped" else 0)
        node = Node("hal", "r0", bus).open()
        node.subscribe(
            "wheels/command",
            lambda msg, seq, st: None,
            max_age_s=3600.0,  # none refused by its stamp: every put is checked in full
        )
        session = node.session
    else:
        cfg = zenoh_config(bus)
        if mode == "cap only":
            caps = flood_caps(DEFAULT_FLOOD_CAP_HZ, "r0", ("wheels/command",))
            cfg.insert_json5("downsampling", json.dumps(caps))
        session = zenoh.open(cfg)
        if mode == "callback":

            def count(_s: zenoh.Sample) -> None:
                heard[0] += 1

            session.declare_subscriber(m.key("r0", "wheels/command"), count)
    if mode in ("nothing", "cap only"):  # a subscriber, or the flooder puts nowhere
        ring = session.declare_subscriber(
            m.key("r0", "wheels/command"), zenoh.handlers.RingChannel(10**7)
        )
    p = start_flooder("stale", [end], rate, True)
    assert p.stdout is not None
    time.sleep(1.0)
    c0, t0 = cpu_s(), time.monotonic()
    heard0 = heard[0]
    h0 = dict(node.received) if node else {}
    time.sleep(window_s)
    c1, t1 = cpu_s(), time.monotonic()
    h1 = dict(node.received) if node else {}
    p.terminate()
    stats = json.loads(p.stdout.read().strip().splitlines()[-1])
    p.wait()
    puts_per_s = stats["puts"] / stats["s"]
    if ring is not None:  # what reached the subscriber, counted after the window
        while ring.try_recv() is not None:
            heard[0] += 1
        heard0 = 0  # the whole flood: a rate over its run
        t0, t1 = 0.0, stats["s"]
    if node:
        in_python = sum(v - h0.get(k, 0) for k, v in h1.items())
        node.close()
    else:
        in_python = heard[0] - heard0
        session.close()
    os.environ.pop("STRATA_FLOOD_CAP_HZ", None)
    cpu_per_s = (c1 - c0) / window_s
    return {
        "puts_per_s": puts_per_s,
        "cores": cpu_per_s,
        "us_per_put": 1e6 * cpu_per_s / puts_per_s,
        "python_per_s": in_python / (t1 - t0),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rate", type=float, default=20_000, help="the flooder's puts/s")
    ap.add_argument("--window", type=float, default=5.0, help="seconds per measurement")
    args = ap.parse_args()
    logging.getLogger("controller").setLevel(logging.ERROR)  # the drops are the point
    print(f"load average (1, 5, 15 min): {os.getloadavg()}, {os.cpu_count()} cores")
    print(f"cap: {flood_caps(DEFAULT_FLOOD_CAP_HZ, 'r0', ('wheels/command',))}")
    for mode in ("nothing", "cap only", "callback", "node", "capped"):
        r = measure(mode, args.rate, args.window)
        print(
            f"{mode:>8}: {r['us_per_put']:.2f} us CPU per put at {r['puts_per_s']:.0f} puts/s "
            f"({r['cores']:.3f} cores; {r['python_per_s']:.0f} samples/s delivered)"
        )
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
