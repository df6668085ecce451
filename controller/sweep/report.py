"""The sweep's outputs: ``sweep.json`` (every training and episode), ``sweep.md``
(tables with Wilson 95 % intervals) and the figures (learning curve, success per
target).

Two intervals per cell (budget, settings, target, strategy):

- across starts: the Wilson interval of all the cell's episodes pooled (successes out
  of seeds x starts), what the episodes say about these trainings;
- across training seeds: the mean of the per-seed success rates, with the Wilson
  interval for that rate on n = the number of seeds (the training seed is the unit
  of replication; wider, and the honest one for "this budget and these settings").

Everything in ``sweep.json`` is a function of the inputs except the keys named
``wall_s`` and ``cpu_s`` and the ``timing`` table (how and where it ran).
"""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path
from typing import Any

FORMAT, VERSION = "strata-sweep", 1
#: the keys whose values vary run to run: wall and CPU times, how the sweep ran
VARYING = ("wall_s", "cpu_s", "build_wall_s", "timing")
Z95 = 1.959963984540054


def wilson(k: float, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for k successes in n trials (k may be a mean rate x n)."""
    if n <= 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def build_doc(
    sc: Any,
    plan: Any,
    trains: dict[str, dict[str, Any]],
    eps: dict[str, dict[str, Any]],
    timing: dict[str, Any],
    code: str,
) -> dict[str, Any]:
    trainings = []
    for k, meta in plan.train_meta.items():
        t = trains[k]
        trainings.append(
            {
                "key": k,
                **meta,
                "explore_planned_s": list(plan.trainings[k].explore_s),
                "explore_s": t["explore_s"],
                "module_counts": t["module_counts"],
                "report": t["report"],
                "wall_s": t["wall_s"],
                "cpu_s": t.get("cpu_s"),
            }
        )
    episodes = []
    for e in plan.episodes:
        r = dict(eps[e.key()])
        episodes.append({**plan.train_meta[e.train_key], "train_key": e.train_key, **r})
    return {
        "format": FORMAT,
        "version": VERSION,
        "code_version": code,
        "config": sc.to_dict(),
        "starts": [list(p) for p in plan.starts],
        "trainings": trainings,
        "episodes": episodes,
        "summary": summarize(sc, trainings, episodes),
        "timing": timing,
    }


def summarize(
    sc: Any, trainings: list[dict[str, Any]], episodes: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    seeds = list(sc.sweep.seeds)
    minutes: dict[tuple[str, str], float] = {}
    for t in trainings:
        minutes.setdefault((t["budget"], t["settings"]), 0.0)
        minutes[(t["budget"], t["settings"])] += t["explore_s"] / 60.0 / len(seeds)
    cells = []
    for sname in sc.settings:
        for bname in sc.budgets:
            for tg in sc.episodes.targets:
                for st in sc.episodes.strategies:
                    group = [
                        e
                        for e in episodes
                        if (e["settings"], e["budget"], e["target"], e["strategy"])
                        == (sname, bname, tg, st)
                    ]
                    per_seed = []
                    for seed in seeds:
                        g = [e for e in group if e["seed"] == seed]
                        ok = [_reach_s(e) for e in g if e["success"]]
                        per_seed.append(
                            {
                                "seed": seed,
                                "n": len(g),
                                "successes": len(ok),
                                "success_rate": len(ok) / len(g) if g else math.nan,
                                "time_median_s": statistics.median(ok) if ok else None,
                            }
                        )
                    k = sum(p["successes"] for p in per_seed)
                    n = sum(p["n"] for p in per_seed)
                    mean_rate = statistics.fmean(p["success_rate"] for p in per_seed)
                    ok = [_reach_s(e) for e in group if e["success"]]
                    times = [p["time_median_s"] for p in per_seed if p["time_median_s"] is not None]
                    cells.append(
                        {
                            "settings": sname,
                            "budget": bname,
                            "explore_min": round(minutes[(bname, sname)], 3),
                            "target": tg,
                            "strategy": st,
                            "n": n,
                            "successes": k,
                            "success_rate": k / n if n else math.nan,
                            "reached_one_tick": sum(
                                bool(e.get("reached", e["success"])) for e in group
                            ),
                            "wilson_starts": list(wilson(k, n)),
                            "seed_mean_rate": mean_rate,
                            "wilson_seeds": list(wilson(mean_rate * len(seeds), len(seeds))),
                            "time_median_s": statistics.median(ok) if ok else None,
                            "time_seed_range_s": [min(times), max(times)] if times else None,
                            "per_seed": per_seed,
                        }
                    )
    return cells


def _reach_s(e: dict[str, Any]) -> float:
    """Robot seconds to an episode's first reach (``time_s`` runs on to the end of the
    hold; records from before the hold have no ``reach_time_s``)."""
    r = e.get("reach_time_s")
    return float(e["time_s"] if r is None else r)


def _pct(lo_hi: list[float]) -> str:
    return f"{100 * lo_hi[0]:.0f}-{100 * lo_hi[1]:.0f} %"


def _pooled_lines(doc: dict[str, Any]) -> list[str]:
    """Held pooled over targets per (settings, budget, strategy), and what the cells
    say together: all-or-none cells, layered against bottom-only cell by cell, held of
    the one-tick reaches, the layered strategy's control per layer, and how far from
    the target's goal distance the held episodes end."""
    eps, summary = doc["episodes"], doc["summary"]
    lines = [
        "",
        "Pooled over targets (Wilson 95 % across starts):",
        "",
        "| settings | budget | strategy | held | 95 % |",
        "|---|---|---|---|---|",
    ]
    groups: dict[tuple[str, str, str], list[int]] = {}
    for c in summary:
        g = groups.setdefault((c["settings"], c["budget"], c["strategy"]), [0, 0])
        g[0] += c["successes"]
        g[1] += c["n"]
    for (sn, bn, st), (k, n) in groups.items():
        lines.append(f"| {sn} | {bn} | {st} | {k}/{n} | {_pct(list(wilson(k, n)))} |")
    cells: dict[tuple[Any, ...], list[bool]] = {}
    for e in eps:
        key = (e["settings"], e["budget"], e["seed"], e["target"], e["strategy"])
        cells.setdefault(key, []).append(bool(e["success"]))
    none = sum(not any(v) for v in cells.values())
    every = sum(all(v) for v in cells.values())
    lines += [
        "",
        f"- Cells of one training, target and strategy: {len(cells)}; none held in {none}, "
        f"every start held in {every}.",
    ]
    cmp = [0, 0, 0]  # layered better, equal, worse than bottom-only
    for key, v in cells.items():
        if key[-1] == "layered" and (*key[:-1], "bottom") in cells:
            d = sum(v) - sum(cells[(*key[:-1], "bottom")])
            cmp[0 if d > 0 else 1 if d == 0 else 2] += 1
    if sum(cmp):
        lines.append(
            f"- Layered against bottom-only, per training and target: better in {cmp[0]}, "
            f"equal in {cmp[1]}, worse in {cmp[2]}."
        )
    reached = sum(bool(e.get("reached", e["success"])) for e in eps)
    lines.append(f"- Held {sum(bool(e['success']) for e in eps)} of {reached} one-tick reaches.")
    ticks: dict[int, int] = {}
    for e in eps:
        if e["strategy"] == "layered":
            for lv, n in enumerate(e.get("level_ticks") or []):
                ticks[lv] = ticks.get(lv, 0) + int(n)
    if sum(ticks.values()):
        share = ", ".join(
            f"layer {lv} {100 * n / sum(ticks.values()):.0f} %" for lv, n in ticks.items() if n
        )
        lines.append(f"- The layered strategy's ticks in control: {share}.")
    for tg in doc["config"]["episodes"]["targets"]:
        off = [
            abs(e["end_goal_distance_m"] - e["target_goal_distance_m"])
            for e in eps
            if e["success"] and e["target"] == tg and "end_goal_distance_m" in e
        ]
        off = [x for x in off if math.isfinite(x)]
        if off:
            lines.append(
                f"- {tg}: the held episodes end {statistics.median(off):.2f} m (median), "
                f"{max(off):.2f} m at most from the target's distance to the goal; "
                f"{sum(x <= 0.3 for x in off)}/{len(off)} within 0.3 m."
            )
    return lines


def markdown(doc: dict[str, Any]) -> str:
    c = doc["config"]
    ep = c["episodes"]
    lines = [
        f"# Sweep {c['sweep']['name']}",
        "",
        f"Training seeds {c['sweep']['seeds']}; budgets (robot s of exploration per layer) "
        + ", ".join(f"{k} {v}" for k, v in c["budgets"].items())
        + f"; settings {', '.join(c['settings'])}. Episodes: {ep['starts']} far, facing-away "
        f"starts (seed {ep['seed']}, >= {ep['min_distance_m']:g} m), at most {ep['max_s']:g} s "
        f"each. Code version {doc['code_version']}.",
        "",
        "Success: the target reached and held (the config's task.hold_s), pooled over "
        "seeds x starts with its Wilson 95 % interval (across starts), and the mean of the "
        "per-seed rates with its Wilson 95 % interval on n = seeds (across training seeds); "
        "one tick: the old test, reached at one observation. Time: median robot seconds "
        "to the first reach over held episodes (the first time the target's tolerance was "
        "met, which may come before a break and the hold that counted); the range of the "
        "per-seed medians.",
        "",
        "| settings | budget | explore (min) | target | strategy | held | one tick | "
        "95 % (starts) | seed mean | 95 % (seeds) | per seed | time (s) | per-seed time (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in doc["summary"]:
        per = " ".join(f"{p['successes']}/{p['n']}" for p in s["per_seed"])
        tm = "-" if s["time_median_s"] is None else f"{s['time_median_s']:.1f}"
        tr = s["time_seed_range_s"]
        trs = "-" if tr is None else f"{tr[0]:.1f}-{tr[1]:.1f}"
        lines.append(
            f"| {s['settings']} | {s['budget']} | {s['explore_min']:.1f} | {s['target']} | "
            f"{s['strategy']} | {s['successes']}/{s['n']} | {s['reached_one_tick']}/{s['n']} | "
            f"{_pct(s['wilson_starts'])} | "
            f"{100 * s['seed_mean_rate']:.0f} % | {_pct(s['wilson_seeds'])} | {per} | {tm} | {trs} |"
        )
    lines += _pooled_lines(doc)
    lines += [
        "",
        "Trainings (modules per layer; held: over all of the training's episodes):",
        "",
        "| settings | budget | seed | explore (min) | modules | held |",
        "|---|---|---|---|---|---|",
    ]
    for t in doc["trainings"]:
        mine = [e for e in doc["episodes"] if e["train_key"] == t["key"]]
        lines.append(
            f"| {t['settings']} | {t['budget']} | {t['seed']} | {t['explore_s'] / 60:.1f} | "
            f"{' / '.join(str(m) for m in t['module_counts'])} | "
            f"{sum(bool(e['success']) for e in mine)}/{len(mine)} |"
        )
    tm = doc["timing"]
    lines += [
        "",
        f"Ran {tm['computed_trainings']} trainings and {tm['computed_episodes']} episodes "
        f"({tm['cached_trainings']} and {tm['cached_episodes']} from the cache) in "
        f"{tm['wall_s']:.0f} s wall on {tm['where']}.",
    ]
    return "\n".join(lines) + "\n"


def figures(doc: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = doc["config"]
    targets, strategies = c["episodes"]["targets"], c["episodes"]["strategies"]
    settings = list(c["settings"])
    styles = ["-", "--", ":", "-."]
    cells = doc["summary"]
    paths = []
    fig, axes = plt.subplots(
        2, len(targets), figsize=(max(6.0, 4.2 * len(targets)), 6.5), squeeze=False, sharex=True
    )
    for j, tg in enumerate(targets):
        for si, sname in enumerate(settings):
            for st in strategies:
                row = [
                    s
                    for s in cells
                    if (s["target"], s["strategy"], s["settings"]) == (tg, st, sname)
                ]
                row.sort(key=lambda s: s["explore_min"])
                x = [s["explore_min"] for s in row]
                label = st if len(settings) == 1 else f"{st} ({sname})"
                ls = styles[si % len(styles)]
                rates = [[p["success_rate"] for p in s["per_seed"]] for s in row]
                ax = axes[0][j]
                (ln,) = ax.plot(x, [s["seed_mean_rate"] for s in row], ls, marker="o", label=label)
                ax.fill_between(
                    x,
                    [min(r) for r in rates],
                    [max(r) for r in rates],
                    color=ln.get_color(),
                    alpha=0.15,
                )
                med = [
                    [p["time_median_s"] for p in s["per_seed"] if p["time_median_s"] is not None]
                    for s in row
                ]
                xs = [xv for xv, m in zip(x, med, strict=True) if m]
                ax = axes[1][j]
                ax.plot(
                    xs,
                    [statistics.median(m) for m in med if m],
                    ls,
                    marker="o",
                    color=ln.get_color(),
                )
                ax.fill_between(
                    xs,
                    [min(m) for m in med if m],
                    [max(m) for m in med if m],
                    color=ln.get_color(),
                    alpha=0.15,
                )
        axes[0][j].set_title(f"target {tg}")
        axes[0][j].set_ylim(-0.02, 1.02)
        axes[1][j].set_xlabel("exploration (robot min, all layers)")
    axes[0][0].set_ylabel("reached and held (mean over seeds)")
    axes[1][0].set_ylabel("time to first reach, held (s, median)")
    axes[0][0].legend(fontsize=8)
    fig.suptitle("learning curve (line: over seeds, band: lowest to highest seed)", fontsize=10)
    fig.tight_layout()
    p = out / "learning_curve.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)

    fig, ax = plt.subplots(figsize=(max(5.0, 1.6 * len(targets) * len(strategies) / 2), 4))
    last = {
        sn: max((s["explore_min"], s["budget"]) for s in cells if s["settings"] == sn)[1]
        for sn in settings
    }
    groups = [(sn, st) for sn in settings for st in strategies]
    w = 0.8 / len(groups)
    for gi, (sn, st) in enumerate(groups):
        row = [
            next(
                s
                for s in cells
                if (s["settings"], s["budget"], s["target"], s["strategy"])
                == (sn, last[sn], tg, st)
            )
            for tg in targets
        ]
        xs = [j + (gi - (len(groups) - 1) / 2) * w for j in range(len(targets))]
        y = [s["seed_mean_rate"] for s in row]
        lo = [s["seed_mean_rate"] - s["wilson_seeds"][0] for s in row]
        hi = [s["wilson_seeds"][1] - s["seed_mean_rate"] for s in row]
        label = st if len(settings) == 1 else f"{st} ({sn}, {last[sn]})"
        ax.bar(xs, y, w, yerr=[lo, hi], capsize=3, label=label)
    ax.set_xticks(range(len(targets)), targets)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("reached and held (seed mean, 95 % across seeds)")
    ax.set_title("success per target at the largest budget")
    ax.legend(fontsize=8)
    fig.tight_layout()
    p = out / "success_per_target.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths


def write(doc: dict[str, Any], out: Path, with_figures: bool = True) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    pj = out / "sweep.json"
    pj.write_text(json.dumps(doc, indent=1, allow_nan=False, default=_nan))
    pm = out / "sweep.md"
    pm.write_text(markdown(doc))
    return [pj, pm] + (figures(doc, out) if with_figures else [])


def _nan(x: Any) -> Any:
    raise TypeError(f"not JSON: {x!r}")


def strip_wall(x: Any) -> Any:
    """``x`` without the keys that vary run to run (``wall_s``, ``timing``)."""
    if isinstance(x, dict):
        return {k: strip_wall(v) for k, v in x.items() if k not in VARYING}
    if isinstance(x, list):
        return [strip_wall(v) for v in x]
    return x
