"""Sections benchmark (run by hand): classify many initial conditions at once.

    python benchmarks/sections.py            # the issue's configuration
    python benchmarks/sections.py --quick    # smaller, for a smoke run

Configuration (issue "Sections"): 4096 initial conditions of a case with r <= 30
(preset ``neighboring_p2``, r = 21), 300 transient meshes, 4 r kept meshes. Measures, in
one run: `gj.classify` on the whole batch (first call including compilation, and a second
call), the split between the engine and the analysis of the points, and the baseline of
classifying the initial conditions one at a time (timed on a subset, extrapolated).
Prints the labels found as a check that the work was real.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--one-at-a-time", type=int, default=32)
    ap.add_argument("--preset", default="neighboring_p2")
    args = ap.parse_args()
    if args.quick:
        args.batch, args.one_at_a_time = 256, 4

    import jax
    import jax.numpy as jnp

    import gearjax as gj

    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; float64 = "
          f"{jax.config.jax_enable_x64}")
    pair = gj.presets.get(args.preset)
    m = pair.nondim()
    r = m.r
    n_trans, n_keep = 300, 4 * r
    rng = np.random.default_rng(0)
    B = args.batch
    ys = jnp.asarray(np.stack([rng.uniform(-2, 4, B), rng.uniform(-2, 2, B)], 1))

    t = time.perf_counter()
    mo = gj.classify(m, ys, n_transient=n_trans, n_keep=n_keep)
    t_first = time.perf_counter() - t
    t = time.perf_counter()
    mo = gj.classify(m, ys, n_transient=n_trans, n_keep=n_keep)
    t_warm = time.perf_counter() - t
    t = time.perf_counter()
    sec = gj.poincare(m, ys, n_trans, n_keep)
    t_engine = time.perf_counter() - t
    t = time.perf_counter()
    gj.analyse_points(sec.points, r)
    t_analysis = time.perf_counter() - t

    k = args.one_at_a_time
    gj.classify(m, ys[0], n_transient=n_trans, n_keep=n_keep)  # compile the single-state path
    t = time.perf_counter()
    singles = [gj.classify(m, ys[i], n_transient=n_trans, n_keep=n_keep) for i in range(k)]
    t_one = (time.perf_counter() - t) / k
    agree = all(s.label == mo.label[i] and int(s.n_clusters) == int(mo.n_clusters[i])
                for i, s in enumerate(singles))

    print(f"\npreset {args.preset!r}: r = {r}, Omega = {float(m.Omega):.3g}; {B} initial "
          f"conditions, {n_trans} transient + {n_keep} kept meshes ({B * (n_trans + n_keep):.3g} "
          "trajectory-meshes)")
    print(f"labels: {mo.counts()}")
    print(f"{'gj.classify, whole batch, first call (with compile)':58s} {t_first:8.2f} s   "
          "(target < 30 s)")
    print(f"{'gj.classify, whole batch, second call':58s} {t_warm:8.2f} s")
    print(f"{'  of which engine (gj.poincare)':58s} {t_engine:8.2f} s")
    print(f"{'  of which analysis of the points (gj.analyse_points)':58s} {t_analysis:8.2f} s")
    print(f"{'baseline: one at a time (x ' + str(B) + ', from ' + str(k) + ')':58s} "
          f"{t_one * B:8.2f} s")
    print(f"ratio one-at-a-time / batch: {t_one * B / t_warm:.1f}x; batch labels equal "
          f"one-at-a-time labels on the {k} checked: {agree}")


if __name__ == "__main__":
    main()
