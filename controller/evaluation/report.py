"""The evaluation's outputs: ``evaluation.json``, a markdown table and PNG figures."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from controller.field import FieldGeometry, draw_field

log = logging.getLogger(__name__)

LABELS = {"layered": "layered", "bottom": "bottom layer only", "flat": "flat Q (this target)"}


def _fmt_s(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}"


def table_markdown(doc: dict[str, Any]) -> str:
    """The result table: one row per (target, strategy); rates from the per-start results."""
    s = doc["settings"]
    lines = [
        f"Starts: {s['starts']} far, facing-away starts (>= {s['min_distance_m']:g} m from the goal), "
        f"seed {s['seed']}, at most {s['max_s']:g} s each; theta_Q {s['theta_q']:g}; "
        f"hierarchy {doc['hierarchy']['module_counts']} modules per layer.",
        "",
        "| target | strategy | reached | success rate | mean time (s) | median time (s) |",
        "|---|---|---|---|---|---|",
    ]
    for run in doc["runs"]:
        lines.append(
            f"| {run['target']} | {LABELS.get(run['strategy'], run['strategy'])} | "
            f"{run['successes']}/{run['n']} | {100 * run['success_rate']:.0f} % | "
            f"{_fmt_s(run['time_mean_s'])} | {_fmt_s(run['time_median_s'])} |"
        )
    pairs = paired(doc)
    if pairs:
        lines += [
            "",
            "Layered against bottom layer only, start by start (time over the starts both reached):",
            "",
            "| target | both reached | layered faster | slower | same | mean difference (s) "
            "| only layered reached | only bottom only |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for t, p in pairs.items():
            diff = "-" if p["mean_diff_s"] is None else f"{p['mean_diff_s']:+.2f}"
            lines.append(
                f"| {t} | {p['both']} | {p['faster']} | {p['slower']} | {p['same']} | {diff} | "
                f"{p['only_layered']} | {p['only_bottom']} |"
            )
    return "\n".join(lines) + "\n"


def paired(doc: dict[str, Any], a: str = "layered", b: str = "bottom") -> dict[str, dict[str, Any]]:
    """Per target run with both strategies ``a`` and ``b``: their episodes from the same
    start compared (``a`` faster / slower / same where both reached; reached by one only)."""
    runs = {(r["target"], r["strategy"]): r["results"] for r in doc["runs"]}
    out: dict[str, dict[str, Any]] = {}
    for (t, strat), ra in runs.items():
        if strat != a or (t, b) not in runs:
            continue
        pairs = list(zip(ra, runs[(t, b)], strict=True))
        d = [x["time_s"] - y["time_s"] for x, y in pairs if x["success"] and y["success"]]
        out[t] = {
            "both": len(d),
            "faster": sum(x < -1e-9 for x in d),
            "slower": sum(x > 1e-9 for x in d),
            "same": sum(abs(x) <= 1e-9 for x in d),
            "mean_diff_s": float(np.mean(d)) if d else None,
            "only_layered": sum(x["success"] and not y["success"] for x, y in pairs),
            "only_bottom": sum(y["success"] and not x["success"] for x, y in pairs),
        }
    return out


def write_json(doc: dict[str, Any], out: Path) -> Path:
    p = out / "evaluation.json"
    p.write_text(json.dumps(doc, indent=1, sort_keys=True))
    return p


def write_figures(doc: dict[str, Any], out: Path, prefix: str = "eval_") -> list[Path]:
    """Success bars, paths of a few runs on the field, time distributions, success vs distance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = doc["runs"]
    paths: list[Path] = []
    names = [f"{r['target']}\n{LABELS.get(r['strategy'], r['strategy'])}" for r in runs]

    fig, ax = plt.subplots(figsize=(max(5, 1.1 * len(runs)), 3.5))
    ax.bar(
        range(len(runs)),
        [100 * r["success_rate"] for r in runs],
        color=[
            "C0" if r["strategy"] == "layered" else "C1" if r["strategy"] == "bottom" else "C2"
            for r in runs
        ],
    )
    ax.set_xticks(range(len(runs)), names, fontsize=7)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 105)
    ax.set_title(f"{doc['settings']['starts']} far, facing-away starts")
    fig.tight_layout()
    paths.append(out / f"{prefix}success.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    w = doc["world"]
    geo = FieldGeometry(*w["field_m"], w["goal_width_m"], tuple(w["goal_xy"]))
    front = [r for r in runs if r["target"] == doc["settings"]["main_target"]]
    if front:
        fig, axes = plt.subplots(1, len(front), figsize=(4.2 * len(front), 3.4), squeeze=False)
        for ax, run in zip(axes[0], front, strict=True):
            draw_field(ax, geo, goal_lw=5.0, labels=False)
            for k, res in enumerate(run["results"][:6]):
                xy = res["path"]
                if not xy:
                    continue
                xs, ys = zip(*xy, strict=True)
                ax.plot(xs, ys, lw=1, color=f"C{k}", ls="-" if res["success"] else ":")
                ax.plot(xs[0], ys[0], "o", color=f"C{k}", ms=4)
                ax.arrow(
                    xs[0],
                    ys[0],
                    0.4 * math.cos(res["start"][2]),
                    0.4 * math.sin(res["start"][2]),
                    color=f"C{k}",
                    head_width=0.12,
                )
            tp = doc["targets"][run["target"]]["pose"]
            ax.plot(tp[0], tp[1], "k*", ms=10)
            ax.set_title(
                f"{LABELS.get(run['strategy'], run['strategy'])} (dotted: failed)", fontsize=8
            )
        fig.tight_layout()
        paths.append(out / f"{prefix}paths.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)

    fig, ax = plt.subplots(figsize=(max(5, 1.1 * len(runs)), 3.5))
    data = [[res["time_s"] for res in r["results"] if res["success"]] for r in runs]
    ax.boxplot([d if d else [math.nan] for d in data], showfliers=True)
    for k, d in enumerate(data):
        ax.plot(
            np.full(len(d), k + 1) + np.linspace(-0.15, 0.15, len(d)) if d else [],
            d,
            ".",
            ms=3,
            color="k",
            alpha=0.5,
        )
    ax.set_xticks(range(1, len(runs) + 1), names, fontsize=7)
    ax.set_ylabel("time to target (s), successes")
    fig.tight_layout()
    paths.append(out / f"{prefix}times.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    if front:
        fig, ax = plt.subplots(figsize=(5, 3.5))
        dists = [res["distance_m"] for res in front[0]["results"]]
        edges = np.linspace(min(dists), max(dists) + 1e-9, 5)
        for run in front:
            d = np.array([res["distance_m"] for res in run["results"]])
            ok = np.array([res["success"] for res in run["results"]], dtype=float)
            mids, rates = [], []
            for a, b in zip(edges[:-1], edges[1:], strict=True):
                sel = (d >= a) & (d < b)
                if sel.any():
                    mids.append((a + b) / 2)
                    rates.append(100 * ok[sel].mean())
            ax.plot(mids, rates, "o-", label=LABELS.get(run["strategy"], run["strategy"]))
        ax.set_xlabel("start distance to the goal (m)")
        ax.set_ylabel("success rate (%)")
        ax.set_ylim(-5, 105)
        ax.legend(fontsize=8)
        fig.tight_layout()
        paths.append(out / f"{prefix}distance.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths
