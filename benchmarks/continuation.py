"""Continuation benchmark (issue 12): a gear branch of 500 points and the precision of its
located fold.

The period-2 branch of preset perfect_p2 switched on at its upper period doubling
(Ω = 2.1064) and continued down through its fold (Ω ≈ 1.2255) and around the loop, 500
points, 2-core CPU, float64, including compilation. Target: ≤ 60 s; the ratio is printed.
Fold precision: the fold located on two branches computed with different step sizes
(ds_max 0.04 and 0.013) must agree to 1e-8 in Ω.

Dendrogram: `gj.track_attractors` of the same preset over 100 values of Ω in [1.0, 2.4] from
256 random states (plus seeds), including compilation. Target: ≤ 120 s. Baseline in the
same run: `gj.basin_fractions` called value by value with the same states and no seeds
or matching (what a user would write without the tracker).

    python benchmarks/continuation.py            # branch, fold precision and dendrogram
    python benchmarks/continuation.py --dendrogram   # the dendrogram only
"""

import json
import sys
import time

import numpy as np

import gearjax as gj


def dendrogram():
    m = gj.presets.perfect_p2().nondim()
    vals = np.linspace(1.0, 2.4, 100)
    t0 = time.perf_counter()
    tr = gj.track_attractors(m, "Omega", vals, ics=256)
    wall = time.perf_counter() - t0
    ev = json.loads(tr.attrs["events"])
    from gearjax._analyses.bifurcation import _common_solver, _ics

    ics = _ics(256, m)
    solver = _common_solver([m.replace(Omega=v) for v in vals], None)
    t0 = time.perf_counter()
    for v in vals:
        gj.basin_fractions(m.replace(Omega=float(v)), ics, solver=solver)
    base = time.perf_counter() - t0
    print(f"dendrogram: 100 values x 256 states in {wall:.1f} s incl. compile ({wall / 50:.2f} of "
          "the 50 s target of issue 24); baseline (basin_fractions value by value, compiled "
          f"already) {base:.1f} s, ratio {wall / base:.2f}; {tr.sizes['attractor']} attractors, "
          + ", ".join(f"{e['type']} {e.get('label', e.get('to'))} at {e['param']:.4f}" for e in ev))


def main():
    if "--dendrogram" in sys.argv:
        dendrogram()
        return
    m = gj.presets.perfect_p2().nondim().replace(Omega=1.2)
    t0 = time.perf_counter()
    orb = gj.find_periodic_orbit(m, np.array([float(m.Fm) + 1.0, 0.0]), 1)
    br = gj.continue_orbit(m, orb, "Omega", 2.2, ds=0.02, ds_max=0.05)
    t1 = time.perf_counter()
    pd = [i for i, e in enumerate(json.loads(br.attrs["events"])) if e["type"] == "period-doubling"]
    print(f"P-1 branch: {br.sizes['point']} points in {t1 - t0:.1f} s (incl. compile); "
          "doublings at "
          + ", ".join(f"{json.loads(br.attrs['events'])[i]['param']:.10f}" for i in pd))
    folds = []
    for ds_max in (0.04, 0.013):
        t0 = time.perf_counter()
        b2 = gj.switch_branch(m, br, pd[1], 1.0, ds=0.01, ds_max=ds_max, max_points=500)
        wall = time.perf_counter() - t0
        f = [e["param"] for e in json.loads(b2.attrs["events"]) if e["type"] == "fold"]
        folds.append(min(f))
        print(f"P-2 branch, ds_max {ds_max}: {b2.sizes['point']} points in {wall:.1f} s "
              f"({wall / 60:.2f} of the 60 s target; {b2.sizes['point'] / wall:.1f} points/s), "
              f"stop: {b2.attrs['stop_reason']}; lowest fold at Omega = {min(f):.12f}")
    print(f"fold located on both: difference {abs(folds[0] - folds[1]):.2e} (target <= 1e-8)")
    dendrogram()


if __name__ == "__main__":
    main()
