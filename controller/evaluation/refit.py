"""Refit the flat module on a saved hierarchy's own experience with other settings, and run it.

A measurement for docs/evaluation.md: why a bottom policy learned from more random
motion can reach less. It takes the bottom-layer transitions stored in a hierarchy
file, optionally only the first N of them (the same stream, less of it), learns the
flat module toward the target (:class:`FlatQ`: one bottom module, the same learner)
with the hierarchy's bottom-layer settings overridden by ``--set``, and runs its
greedy policy from the seeded far, facing-away starts of ``strata evaluate``.

For each variant it prints the success and, from the fitted Q alone, how flat the
values are over the omni nodes the data visits (min / median / max of max_a Q) and
the share of those nodes whose greedy action turns on the spot.

    python -m controller.evaluation.refit --hierarchy DEMO/hierarchy.npz --starts 12 \\
        --variant "" --variant first=6680 --variant gamma=0.9,discount_per=step
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import ConfigError, load_config
from controller.evaluation.runner import (
    EpisodeRecord,
    EpisodeRunner,
    _FlatPolicy,
    make_starts,
    summarize,
    target_state,
    world_geometry,
)
from controller.learning import FlatQ
from controller.learning.config import LayerConfig
from controller.learning.contrib import REP_TORQUES
from controller.learning.errors import LearningConfigError
from controller.learning.layer import _pairs
from controller.progress import Progress

#: representative actions that turn on the spot: (-1, 1) and (1, -1)
SPIN = np.flatnonzero(REP_TORQUES[:, 0] == -REP_TORQUES[:, 1])
SPIN = SPIN[np.abs(REP_TORQUES[SPIN, 0]) == 1.0]


def parse_variant(text: str) -> dict[str, Any]:
    """``"gamma=0.9,discount_per=step,first=6680"`` -> a dict (numbers as numbers); "" -> {}."""
    out: dict[str, Any] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, val = part.partition("=")
        if not sep or not key:
            raise ConfigError(f"variant {text!r}: expected KEY=VALUE[,KEY=VALUE], got {part!r}")
        try:
            out[key] = int(val) if key == "first" else float(val)
        except ValueError:
            if key == "first":
                raise ConfigError(f"variant {text!r}: first must be a whole number, got {val!r}") from None
            out[key] = val
    return out


def value_shape(flat: FlatQ, tr: Any, n_bottom_states: int, first_omni: int) -> dict[str, float]:
    """Over the omni nodes ``tr`` touches: min / median / max of max_a Q, and the share that spin."""
    f, c, _ = _pairs(tr, flat.layer.n_actions)
    weight = np.bincount(f // flat.layer.n_actions, c, minlength=n_bottom_states)
    nodes = np.flatnonzero(weight[first_omni:] > 0) + first_omni
    nodes = nodes[nodes != flat.goal]
    Q = flat.layer.Q[0]
    if nodes.size == 0:
        return {"nodes": 0}
    v = Q[nodes].max(axis=1)
    spin = np.isin(Q[nodes].argmax(axis=1), SPIN)
    return {"nodes": int(nodes.size), "v_min": float(v.min()), "v_median": float(np.median(v)),
            "v_max": float(v.max()), "spin_share": float(spin.mean())}


def _settings(base: LayerConfig, v: dict[str, Any]) -> tuple[int | None, LayerConfig]:
    """(first N transitions or None, the bottom-layer settings) of one variant; ConfigError if bad."""
    settings = dict(v)
    first = settings.pop("first", None)
    if first is not None and first < 1:
        raise ConfigError(f"variant {v}: first must be >= 1, got {first}")
    known = {f.name for f in dataclasses.fields(LayerConfig)}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise ConfigError(f"variant {v}: unknown bottom-layer setting(s) {', '.join(unknown)}; "
                          f"known: {', '.join(sorted(known))}")
    for k, x in settings.items():  # the type each setting has (60 -> int for fitted_max_iter)
        cur = getattr(base, k)
        if isinstance(cur, int) and isinstance(x, float) and x.is_integer():
            settings[k] = int(x)
    lc = dataclasses.replace(base, **settings)
    try:
        lc.validate("bottom_layer")
    except LearningConfigError as exc:
        raise ConfigError(f"variant {v}: {exc}") from None
    return first, lc


def refit(cfg: dict[str, Any], hierarchy: str | Path, variants: list[dict[str, Any]], *, starts: int,
          seed: int, target: str, max_s: float, min_distance_m: float = 5.0,
          show: bool = True) -> dict[str, Any]:
    field_lw, goal = world_geometry(cfg)
    pts = make_starts(starts, seed, field_lw, goal, min_distance_m)
    out: dict[str, Any] = {"hierarchy": str(hierarchy), "target": target, "starts": starts, "seed": seed,
                           "max_s": max_s, "variants": []}
    with EpisodeRunner(cfg, hierarchy, max_s=max_s) as r:
        h = r.h
        if not h.data or len(h.data[0]) == 0:
            raise ConfigError(f"{hierarchy}: holds no bottom-layer transitions to refit from")
        ts = target_state(h, r.target(target))
        first_omni = h.cfg.bottom.grid_n ** 2 * (len(h.cfg.bottom.cameras) - 1)
        plans = [(v, *_settings(h.cfg.layer(0), v)) for v in variants]  # all checked before any run
        for v, first, lc in plans:
            tr = h.data[0] if first is None else h.data[0].subset(slice(0, first))
            t0 = time.monotonic()
            flat = FlatQ(ts, h.n_bottom_states, h.n_bottom_actions, lc, goal=FlatQ.best_goal(ts, tr))
            fit = flat.learn(tr)
            recs = []
            prog = Progress(len(pts), "episodes", label=f"{_name(v)}: ", enabled=show)
            for k, p in enumerate(pts):
                res = r.sim.episode(_FlatPolicy(h, flat), r.target(target), p, max_s=max_s, tol=r.tol)
                recs.append(EpisodeRecord(target, "flat", k, p, 0.0, res.success, res.time_s, res.ticks, 0))
                prog.update(k + 1)
            prog.close()
            row = {"variant": v, "settings": dataclasses.asdict(lc), "transitions": len(tr),
                   "robot_s": float(tr.dt.sum()), "goal": flat.goal,
                   "fit_sweeps": fit.iterations if fit else None,
                   **value_shape(flat, tr, h.n_bottom_states, first_omni), **summarize(recs),
                   "wall_s": time.monotonic() - t0}
            out["variants"].append(row)
    return out


def _name(v: dict[str, Any]) -> str:
    return ",".join(f"{k}={x}" for k, x in v.items()) or "as saved"


def _fmt(row: dict[str, Any]) -> str:
    t = row.get("time_mean_s")
    ts = f"{t:.1f}" if t is not None else "-"
    return (f"{_name(row['variant']):<36} {row['transitions']:>7} {row['robot_s'] / 60:>6.1f}"
            f" {row['successes']:>3}/{row['n']:<3}"
            f" {ts:>6}  {row.get('v_min', float('nan')):.2f}"
            f" {row.get('v_median', float('nan')):.2f} {row.get('v_max', float('nan')):.2f}"
            f" {100 * row.get('spin_share', float('nan')):>5.0f} %")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m controller.evaluation.refit", description=__doc__.split("\n")[0])
    ap.add_argument("--hierarchy", required=True, help="a saved hierarchy (with its stored transitions)")
    ap.add_argument("--variant", action="append", default=None,
                    help="bottom-layer settings KEY=VALUE[,...] (and first=N: the first N transitions only); "
                         "repeat for several; \"\" = as saved (default)")
    ap.add_argument("--starts", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1, help="seed of the starts (default 1)")
    ap.add_argument("--target", default="front")
    ap.add_argument("--max-s", type=float, default=45.0)
    ap.add_argument("--config", default=None, help="a TOML file merged over the default configuration")
    ap.add_argument("--json", default=None, help="write the results here too")
    ap.add_argument("-q", "--quiet", action="store_true")
    a = ap.parse_args(argv)
    try:
        variants = [parse_variant(t) for t in (a.variant or [""])]
        res = refit(load_config(a.config), a.hierarchy, variants, starts=a.starts, seed=a.seed,
                    target=a.target, max_s=a.max_s, show=not a.quiet)
    except (ConfigError, OSError) as exc:
        print(f"refit: {exc}", file=sys.stderr)
        return 2
    print(f"{a.hierarchy}, target {a.target}, {a.starts} starts of seed {a.seed}, max {a.max_s:g} s")
    print(f"{'variant':<36} {'trans.':>7} {'min':>6} {'reached':>7} {'time':>6}  value over omni nodes  spin")
    for row in res["variants"]:
        print(_fmt(row))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
