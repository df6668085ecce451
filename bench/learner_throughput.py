"""Throughput of one bottom layer: 40 modules, 162 states (9 x 9 per camera), 9 actions.

Prints transitions per second of the online update (the averager form and eq. (4);
one transition at a time, and in mini-batches), the same update as a plain per-module
Python loop (the ratio is measured in this run), bytes per module, and the fitted
solution on two hours of experience at 30 Hz (216 000 frames) for 40 modules, both as
per-frame transitions and as SMDP transitions cut from them. One core; no threads.

    python bench/learner_throughput.py [--quick] [--skip-fitted]

Online rates are the best of 3 runs (on a shared machine noise only slows).

The last line printed is ``transitions_per_s=N ratio_vs_loop=R`` (N: the averager in
mini-batches of 256, the fastest online form; R: N over the Python loop's rate; the
one-at-a-time ratio is printed above it).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from controller.learning import LayerConfig, Transitions, cut  # noqa: E402
from controller.learning.contrib import bottom_state, torque_weights  # noqa: E402
from controller.learning.layer import Layer  # noqa: E402


def random_stream(n_frames: int, seed: int) -> tuple[list, list, list, list]:
    """A smooth random walk of both centroids with torques held 0.3-3 s (30 Hz frames)."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform(0.1, 0.9, size=4)
    vel = np.zeros(4)
    states, actions, keys, dts = [], [], [], []
    left, tq = 0, (0.0, 0.0)
    for _ in range(n_frames):
        if left <= 0:
            tq = tuple(float(x) for x in rng.uniform(-1, 1, size=2))
            left = int(rng.integers(9, 91))
            vel = rng.normal(0, 0.004, size=4)
        uv = np.clip(uv + vel, 0.0, 1.0)
        vel[(uv <= 0) | (uv >= 1)] *= -1
        views = {"wide": (uv[0], uv[1]), "omni": (uv[2], uv[3])}
        states.append(bottom_state(views))
        actions.append(torque_weights(*tq))
        keys.append(tq)
        dts.append(1 / 30)
        left -= 1
    return states, actions, keys, dts


def python_loop_update(
    Q: np.ndarray, goals: list[int], tr: Transitions, alpha: float, gamma: float
) -> None:
    """The same averager update, one module and one entry at a time in plain Python."""
    n_mod, _, n_act = Q.shape
    for n in range(len(tr)):
        si, sw = tr.s_idx[n].tolist(), tr.s_w[n].tolist()
        ai, aw = tr.a_idx[n].tolist(), tr.a_w[n].tolist()
        s2i, s2w = tr.s2_idx[n].tolist(), tr.s2_w[n].tolist()
        at = [x for x in tr.s2_at[n].tolist() if x >= 0]
        disc = gamma ** float(tr.dt[n])
        for m in range(n_mod):
            if goals[m] in at:
                target = disc
            else:
                # eq. (2) and (3) at s'
                astar = [0.0] * n_act
                for i, w in zip(s2i, s2w, strict=True):
                    row = Q[m, i]
                    best = 0
                    for j in range(1, n_act):
                        if row[j] > row[best]:
                            best = j
                    astar[best] += w
                v = 0.0
                for i, w in zip(s2i, s2w, strict=True):
                    for j in range(n_act):
                        v += w * astar[j] * Q[m, i, j]
                target = disc * v
            for i, w in zip(si, sw, strict=True):
                for j, wa in zip(ai, aw, strict=True):
                    c = w * wa
                    if c > 0:
                        Q[m, i, j] += alpha * c * (target - Q[m, i, j])


def rate(fn, n: int, repeat: int = 1) -> tuple[float, float]:
    """n / seconds of ``fn``, the best of ``repeat`` runs (a shared machine adds noise, never speed)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return n / best, best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller runs (CI smoke)")
    ap.add_argument("--skip-fitted", action="store_true", help="online rows only")
    args = ap.parse_args()
    n_mod, n_frames = 40, 216_000
    n_online = 4_000 if args.quick else 20_000
    n_loop = 100 if args.quick else 400
    st, ac, ke, dt = random_stream(n_frames, seed=0)
    frame_tr = cut(st, ac, ke, dt, mode="frame")
    smdp_tr = cut(st, ac, ke, dt, mode="smdp", max_step_s=3.0)
    print(
        f"experience: {n_frames} frames (2 h at 30 Hz) -> {len(frame_tr)} per-frame, "
        f"{len(smdp_tr)} SMDP transitions"
    )
    rng = np.random.default_rng(1)
    goals = rng.choice(162, size=n_mod, replace=False)

    def layer(form: str, batch: int) -> Layer:
        L = Layer(
            162,
            9,
            LayerConfig(
                learner="online", online_form=form, online_batch=batch, alpha=0.1, v_form="eq3"
            ),
        )
        for g in goals:
            L.add_module(int(g))
        L.Q[:] = rng.uniform(0, 0.5, size=L.Q.shape)  # a learned-looking Q: argmax not trivial
        return L

    tr = frame_tr.subset(slice(0, n_online))
    results = {}
    for form in ("averager", "eq4"):
        for batch in (1, 256):
            L = layer(form, batch)
            r, secs = rate(lambda L=L: L.update_online(tr), len(tr), repeat=3)
            results[(form, batch)] = r
            print(
                f"online {form:8s} batch {batch:3d}: {r:10.0f} transitions/s ({len(tr)} in {secs:.2f} s)"
            )
    Lp = layer("averager", 1)
    Qp = Lp.Q.copy()
    trl = frame_tr.subset(slice(0, n_loop))
    r_loop, secs = rate(
        lambda: python_loop_update(Qp, [int(g) for g in goals], trl, 0.1, 0.7), n_loop, repeat=3
    )
    print(
        f"python per-module loop (averager): {r_loop:10.1f} transitions/s ({n_loop} in {secs:.2f} s)"
    )
    # the loop and the array update give the same numbers
    Lc = layer("averager", 1)
    Lc.Q[:] = Lp.Q
    Qc = Lc.Q.copy()
    python_loop_update(Qc, [int(g) for g in goals], trl.subset(slice(0, 50)), 0.1, 0.7)
    Lc.update_online(trl.subset(slice(0, 50)))
    print(f"loop vs array update, max |dQ| after 50 transitions: {np.abs(Qc - Lc.Q).max():.2e}")
    print(f"bytes per module: {Lp.nbytes_per_module()} (Q float64 162 x 9 + goal, id, count)")
    ratio = results[("averager", 1)] / r_loop
    print(
        f"ratio one-at-a-time array update / python loop: {ratio:.0f}x; "
        f"mini-batch 256 / loop: {results[('averager', 256)] / r_loop:.0f}x"
    )
    t_online = len(frame_tr) / results[("averager", 256)]
    print(
        f"two hours of experience ({len(frame_tr)} per-frame transitions) online, batch 256: {t_online:.1f} s"
    )
    for name, data in () if args.skip_fitted else (("SMDP", smdp_tr), ("per-frame", frame_tr)):
        # per-frame steps discount by only 0.7**(1/30) = 0.988, so values creep one frame
        # per sweep and settling takes hundreds of sweeps: time 20 of them there
        sweeps = 200 if name == "SMDP" else 20
        if args.quick:
            data, sweeps = data.subset(slice(0, 20_000)), min(sweeps, 20)
        L = Layer(162, 9, LayerConfig(learner="fitted", fitted_tol=1e-4, fitted_max_iter=sweeps))
        for g in goals:
            L.add_module(int(g))
        t0 = time.perf_counter()
        rep = L.fit(data)
        secs = time.perf_counter() - t0
        print(
            f"fitted, {name}: {len(data)} transitions x {n_mod} modules: {secs:.1f} s, "
            f"{rep.iterations} sweeps ({secs / max(rep.iterations, 1):.2f} s each), converged={rep.converged}"
        )
    best = results[("averager", 256)]
    print(f"transitions_per_s={best:.0f} ratio_vs_loop={best / r_loop:.0f}")


if __name__ == "__main__":
    main()
