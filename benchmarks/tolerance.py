"""Tolerance-study benchmark (run by hand; in a fresh process with an empty compilation cache,
so compilation is included).

    python benchmarks/tolerance.py            # 4 classes x 32 sets x 1 point x 256 states
    python benchmarks/tolerance.py --quick    # 2 classes x 4 sets x 64 states

The pair: the 21/26, m = 2 mm drawing of docs/geometry.md at 80 N m on the pinion, its
mesh stiffness reduced to the fundamental (``n_harmonics=1``, κ₁ = 0.35, as the seed's
one-harmonic model; 8 substeps per mesh), at Ω = 1.6 where the perfect pair has a smooth
P-1 beside a P-2 with contact loss. Classes 3, 5, 7, 9 (r = 546 for every set).
Baseline in the same run: `gj.basin_fractions` set by set (the pairs built by hand), timed
on a sample of sets after its compilation and extrapolated, plus that compilation.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _cold import answer, cold_child


def _setup(n_ics, harmonics):
    import gearjax as gj

    g = gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02,
                        thickness_allowance=(20e-6, 20e-6))
    pair = gj.GearPair.from_geometry(g, torque=80.0, speed=1.0, n_harmonics=harmonics)
    rng = np.random.default_rng(0)
    ics = np.stack([rng.uniform(-2, 4, n_ics), rng.uniform(-2, 2, n_ics)], 1)
    return gj, g, pair, {"omega_m": 1.6 * pair.omega_n}, ics


def _study(grades, n_sets, n_ics, harmonics):
    gj, g, pair, point, ics = _setup(n_ics, harmonics)
    t = time.perf_counter()
    ds = gj.tolerance_study(pair, grades, n_sets, point, ics=ics)
    dt = time.perf_counter() - t
    return {"time": dt, "grades": [str(x) for x in ds["grade"].values],
            "mean_bs": ds["mean_basin_stability"].values[:, 0].tolist(),
            "mean_bs_err": ds["mean_basin_stability_error"].values[:, 0].tolist(),
            "p_only": ds["p_smooth_only"].values[:, 0].tolist(),
            "worst": ds["worst_basin_stability"].values[:, 0].tolist(),
            "r": ds["r_median"].values.tolist()}


def _baseline(grades, n_sets, n_ics, harmonics, sample):
    gj, g, pair, point, ics = _setup(n_ics, harmonics)
    jobs = [(A, j) for A in grades for j in range(n_sets)]
    pick = [jobs[i] for i in np.random.default_rng(1).choice(len(jobs), sample + 1, replace=False)]

    def one(A, j):
        p = pair.replace(omega_m=point["omega_m"], delta_p=gj.pitch.from_grade(g, A, 0, seed=2 * j),
                         delta_g=gj.pitch.from_grade(g, A, 1, seed=2 * j + 1))
        gj.basin_fractions(p.nondim(), ics)

    t = time.perf_counter()
    one(*pick[0])
    first = time.perf_counter() - t
    t = time.perf_counter()
    for job in pick[1:]:
        one(*job)
    per = (time.perf_counter() - t) / sample
    return {"first": first, "per_set": per, "estimate": first + per * (len(jobs) - 1)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--harmonics", type=int, default=1)
    ap.add_argument("--child", nargs=2)
    a = ap.parse_args()
    if a.child:
        return answer(a.child, {"study": _study, "baseline": _baseline})
    grades, n_sets, n_ics, sample = ([5, 9], 4, 64, 3) if a.quick else ([3, 5, 7, 9], 32, 256, 8)
    got = cold_child(__file__, "study", grades, n_sets, n_ics, a.harmonics)
    base = cold_child(__file__, "baseline", grades, n_sets, n_ics, a.harmonics, sample)
    print(f"tolerance study: classes {grades} x {n_sets} sets x 1 point x {n_ics} states, "
          f"21/26 drawing at 80 N m, Ω = 1.6, {a.harmonics} stiffness harmonic(s):")
    print(f"  gj.tolerance_study      {got['time']:8.1f} s  (cold, compilation included; target "
          f"<= 300 s for 4 x 32 x 256)")
    print(f"  set-by-set baseline     {base['estimate']:8.1f} s  (first set {base['first']:.1f} s, "
          f"then {base['per_set']:.2f} s a set over {sample} sampled sets)")
    print(f"  ratio baseline / study  {base['estimate'] / got['time']:8.2f}")
    for k, gr in enumerate(got["grades"]):
        print(f"  class {gr:>2}: r = {got['r'][k]:.0f}, mean basin stability of the smooth motion "
              f"{got['mean_bs'][k]:.3f} ± {got['mean_bs_err'][k]:.3f}, worst set "
              f"{got['worst'][k]:.3f}, P(smooth N-1 only) {got['p_only'][k]:.2f}")


if __name__ == "__main__":
    main()
