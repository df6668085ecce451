"""Refit the flat module on a saved hierarchy's own experience with other settings, and run it.

A measurement for docs/evaluation.md: why a bottom policy learned from more random
motion can reach less. It takes the bottom-layer transitions stored in a hierarchy
file, optionally only the first N of them (the same stream, less of it), learns the
flat module toward the target (:class:`FlatQ`: one bottom module, the same learner)
with the hierarchy's bottom-layer settings overridden by ``--variant``, and runs its
greedy policy from the seeded far, facing-away starts of ``strata evaluate`` (the same
``--seed``, ``--max-s`` and ``--min-distance`` give the same starts).

For each variant it prints the success and, from the fitted Q alone, how flat the
values are over the omni nodes the transitions start from (min / median / max of
max_a Q; the goal and nodes with no value excluded) and the share of those nodes
whose greedy action turns on the spot.

    python bench/refit.py --hierarchy DEMO/hierarchy.npz --starts 12 --seed 1 \\
        --max-s 45 --variant "" --variant first=6680 --variant gamma=0.9,discount_per=step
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

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.config import ConfigError, StrataConfig, load_config, parse_overrides
from controller.evaluation.runner import (
    EpisodeRunner,
    Job,
    _FlatPolicy,
    flat_for,
    make_starts,
    summarize,
    target_state,
)
from controller.field import load_field
from controller.learning import FlatQ, Hierarchy, load
from controller.learning.config import LayerConfig, LearningConfig
from controller.learning.contrib import REP_TORQUES
from controller.learning.errors import LearningConfigError, LearningError
from controller.learning.layer import _pairs
from controller.learning.transitions import Transitions
from controller.progress import Progress
from hal.coerce import deep_merge

#: representative actions that turn on the spot: (-1, 1) and (1, -1)
SPIN = np.flatnonzero((REP_TORQUES[:, 0] == -REP_TORQUES[:, 1]) & (REP_TORQUES[:, 0] != 0))


def parse_variant(text: str) -> dict[str, Any]:
    """``"gamma=0.9,discount_per=step,first=6680"`` -> ``{"gamma": 0.9, ...}``: keys of
    the ``[learning.bottom_layer]`` table, each typed and checked by the config's one
    KEY=VALUE parser (:func:`controller.config.parse_overrides`), plus ``first``; "" -> {}."""
    parts = [p.strip() for p in text.split(",") if p.strip()]
    firsts = [p for p in parts if p.partition("=")[0].strip() == "first"]
    if len(firsts) > 1:
        raise ConfigError(f"variant {text!r}: first is given twice")
    out: dict[str, Any] = {}
    try:
        out.update(
            parse_overrides(
                [p for p in parts if p not in firsts], LayerConfig, "learning.bottom_layer"
            )
        )
    except ConfigError as exc:
        raise ConfigError(f"variant {text!r}: {exc}") from None
    for part in firsts:
        val = part.partition("=")[2].strip()
        try:
            out["first"] = int(val)
        except ValueError:
            raise ConfigError(
                f"variant {text!r}: first must be a whole number, got {val!r}"
            ) from None
    return out


def value_shape(flat: FlatQ, tr: Transitions, omni: range) -> dict[str, float]:
    """Over the omni nodes (indices ``omni``) that transitions of ``tr`` start from, its goal
    and nodes with no value (Q 0 for every action) excluded: min / median / max of
    max_a Q, and the share whose greedy action turns on the spot."""
    n_a = flat.layer.n_actions
    f, c, _ = _pairs(tr, n_a)
    weight = np.bincount(f // n_a, c, minlength=flat.layer.n_states)
    Q = flat.layer.Q[0]
    nodes = np.array(
        [i for i in omni if weight[i] > 0 and i != flat.goal and Q[i].max() > 0], dtype=np.int64
    )
    if nodes.size == 0:
        return {"nodes": 0}
    v = Q[nodes].max(axis=1)
    spin = np.isin(Q[nodes].argmax(axis=1), SPIN)
    return {
        "nodes": int(nodes.size),
        "v_min": float(v.min()),
        "v_median": float(np.median(v)),
        "v_max": float(v.max()),
        "spin_share": float(spin.mean()),
    }


def run_flat(
    r: EpisodeRunner,
    h: Hierarchy,
    flat: FlatQ,
    target: str,
    pts: list[Any],
    label: str,
    show: bool,
) -> list[Any]:
    """The flat module's greedy policy from every start, with a progress line."""
    prog = Progress(len(pts), "episodes", label=label, enabled=show)
    recs = []
    for k, p in enumerate(pts):
        recs.append(r.run(Job(target, "flat", k, p), _FlatPolicy(h, flat)))
        prog.update(k + 1)
    prog.close()
    return recs


def omni_block(h: Hierarchy) -> range:
    """The omni camera's bottom-layer state indices (ConfigError if it has none)."""
    cams, n = tuple(h.cfg.bottom.cameras), h.cfg.bottom.grid_n
    if "omni" not in cams:
        raise ConfigError(
            f"the hierarchy's bottom layer has no omni camera (cameras: {', '.join(cams)})"
        )
    c = cams.index("omni")
    return range(c * n * n, (c + 1) * n * n)


def _settings(base: LearningConfig, v: dict[str, Any], n: int) -> tuple[int | None, LayerConfig]:
    """(first N transitions or None, the bottom-layer settings) of one variant, for a
    hierarchy with settings ``base`` holding ``n`` bottom transitions; ConfigError if
    bad (checked as a ``[learning.bottom_layer]`` table is)."""
    settings = dict(v)
    first = settings.pop("first", None)
    if first is not None and not 1 <= first <= n:
        raise ConfigError(
            f"variant {v}: first must be in [1, {n}] (the transitions stored), got {first}"
        )
    try:
        d = deep_merge(base.to_dict(), {"bottom_layer": settings})
        return first, LearningConfig.from_dict(d).bottom_layer
    except LearningConfigError as exc:
        raise ConfigError(f"variant {v}: {exc}") from None


def refit(
    cfg: StrataConfig,
    hierarchy: str | Path,
    variants: list[dict[str, Any]],
    *,
    starts: int,
    seed: int,
    target: str,
    max_s: float,
    min_distance_m: float = 5.0,
    show: bool = True,
) -> dict[str, Any]:
    """Per variant: the flat module refitted and run from the starts (the rows of the table)."""
    if max_s <= 0:
        raise ConfigError(f"--max-s must be > 0 s, got {max_s!r}")
    h = load(hierarchy)
    if not h.data or len(h.data[0]) == 0:
        raise ConfigError(f"{hierarchy}: holds no bottom-layer transitions to refit from")
    omni = omni_block(h)
    plans = [(v, *_settings(h.cfg, v, len(h.data[0]))) for v in variants]  # all checked first
    geo = load_field(cfg)
    field_lw, goal = geo.size, geo.goal_xy
    pts = make_starts(starts, seed, field_lw, goal, min_distance_m)
    out: dict[str, Any] = {
        "hierarchy": str(hierarchy),
        "target": target,
        "starts": starts,
        "seed": seed,
        "max_s": max_s,
        "min_distance_m": min_distance_m,
        "variants": [],
    }
    with EpisodeRunner(cfg, h, max_s=max_s) as r:
        ts = target_state(h, r.target(target))
        for v, first, lc in plans:
            tr = h.data[0] if first is None else h.data[0].subset(slice(0, first))
            t0 = time.monotonic()
            try:
                flat = flat_for(h, ts, lc, tr)
            except LearningError as exc:
                raise ConfigError(f"variant {v}: the learner failed: {exc}") from None
            fit = flat.fit
            recs = run_flat(r, h, flat, target, pts, f"{_name(v)}: ", show)
            out["variants"].append(
                {
                    "variant": v,
                    "settings": dataclasses.asdict(lc),
                    "transitions": len(tr),
                    "robot_s": float(tr.dt.sum()),
                    "goal": flat.goal,
                    # SMDP steps of at most two control ticks (the node changed at once)
                    "short_step_share": float(np.mean(tr.dt <= 2 * cfg.hal.period_s + 1e-9)),
                    "fit": dataclasses.asdict(fit) if fit else None,
                    **value_shape(flat, tr, omni),
                    **summarize(recs),
                    "results": [
                        {"success": x.success, "time_s": x.time_s, "ticks": x.ticks} for x in recs
                    ],
                    "wall_s": time.monotonic() - t0,
                }
            )
    return out


def _name(v: dict[str, Any]) -> str:
    return ",".join(f"{k}={x}" for k, x in v.items()) or "as saved"


HEADER = (
    f"{'variant':<44} {'trans.':>7} {'motion':>7} {'goal':>5} {'reached':>7} {'time':>6}"
    f"  {'max_a Q over omni nodes':>23} {'spin':>5}"
)


def _fmt(row: dict[str, Any]) -> str:
    t = row.get("time_mean_s")
    ts = f"{t:.1f} s" if t is not None else "-"
    fit = row.get("fit") or {}
    name = _name(row["variant"]) + ("" if fit.get("converged", True) else " (fit not settled)")
    vals = (
        f"{row['v_min']:.2f} / {row['v_median']:.2f} / {row['v_max']:.2f}"
        if row.get("nodes")
        else "-"
    )
    spin = f"{100 * row['spin_share']:.0f} %" if row.get("nodes") else "-"
    return (
        f"{name:<44} {row['transitions']:>7} {row['robot_s'] / 60:>5.1f} m {row['goal']:>5}"
        f" {row['successes']:>3}/{row['n']:<3} {ts:>6}  {vals:>23} {spin:>5}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python bench/refit.py", description=__doc__.split("\n")[0])
    ap.add_argument(
        "--hierarchy", required=True, help="a saved hierarchy (with its stored transitions)"
    )
    ap.add_argument(
        "--variant",
        action="append",
        default=None,
        help="bottom-layer settings KEY=VALUE[,...] (and first=N: the first N transitions only); "
        'repeat for several; "" = as saved (default)',
    )
    ap.add_argument("--starts", type=int, default=12)
    ap.add_argument(
        "--seed", type=int, default=0, help="seed of the starts (as strata evaluate's; default 0)"
    )
    ap.add_argument("--target", default="front")
    ap.add_argument(
        "--max-s", type=float, default=60.0, help="robot seconds per episode (default 60)"
    )
    ap.add_argument(
        "--min-distance", type=float, default=5.0, help="starts at least this far from the goal, m"
    )
    ap.add_argument(
        "--config", default=None, help="a TOML file merged over the default configuration"
    )
    ap.add_argument("--json", default=None, help="write the results here too")
    ap.add_argument("-q", "--quiet", action="store_true")
    a = ap.parse_args(argv)
    try:
        variants = [parse_variant(t) for t in (a.variant or [""])]
        res = refit(
            load_config(a.config),
            a.hierarchy,
            variants,
            starts=a.starts,
            seed=a.seed,
            target=a.target,
            max_s=a.max_s,
            min_distance_m=a.min_distance,
            show=not a.quiet,
        )
        if a.json:
            Path(a.json).write_text(json.dumps(res, indent=1))
    except (ConfigError, LearningError, OSError) as exc:
        print(f"refit: {exc}", file=sys.stderr)
        return 2
    print(
        f"{a.hierarchy}, target {a.target}, {a.starts} starts of seed {a.seed} (>= {a.min_distance:g} m), "
        f"at most {a.max_s:g} s each"
    )
    print(HEADER)
    for row in res["variants"]:
        print(_fmt(row))
    print(
        "SMDP steps of at most 2 ticks: "
        + ", ".join(
            f"{_name(r['variant'])} {100 * r['short_step_share']:.0f} %" for r in res["variants"]
        )
    )
    if a.json:
        print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
