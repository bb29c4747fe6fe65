"""The figures and numbers of docs/design.md and docs/report_seed.md §5 (run by hand, about
10 minutes on the 2-core CPU):

    python docs/make_design_figures.py [map_n2] [map_seed] [tolerance]

- figures/design_map_n2.png: `neighboring_p2` (r = 21) over Ω × F̄_m, 30 × 16, 128 states;
- figures/design_map_seed.png: the seed-like pair (preset `seed` with κ₁ = 0.3, r = 546)
  over ω_m × F_m, 20 × 8, 64 states, with the period-doubling of P-1 and the fold of the
  period-2 branch of the perfect pair from `gj.continue_orbit` at four loads;
- figures/design_tolerance.png: the 21/26 drawing at 80 N m (one stiffness harmonic),
  Ω = 1.6: the perfect pair and classes 3, 5, 7, 9, 16 sets each, 128 states.
The numbers quoted in the docs are printed.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import gearjax as gj  # noqa: E402

FIG = Path(__file__).parent / "figures"


def _states(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(-2, 4, n), rng.uniform(-2, 2, n)], 1)


def _summary(ds, name):
    done = ds["computed"].values
    n = ds["n_attractors"].values
    print(f"{name}: {ds.sizes['attractor']} identities, labels "
          f"{sorted(set(ds['label'].values.ravel()) - {''})}; multi-stable "
          f"{np.mean(n[done] > 1):.2f}, no smooth attractor {ds.attrs['no_desired']} points, safe "
          f"{ds['safe'].values.mean():.2f}")
    p1, p2 = ds.attrs["p1"], ds.attrs["p2"]
    bs = ds["basin_stability"].values
    for j, v in enumerate(ds[p2].values):
        print(f"  {p2} = {v:.4g}: mean basin stability {bs[:, j].mean():.2f}, safe at {p1} = "
              f"{np.round(ds[p1].values[ds['safe'].values[:, j]], 3).tolist()}")


def map_n2():
    m = gj.presets.neighboring_p2().nondim()
    ds = gj.operating_map(m, {"Omega": np.linspace(1.2, 2.4, 30), "Fm": np.linspace(0.2, 2.0, 16)},
                          ics=_states(128), progress=True)
    _summary(ds, "neighboring_p2")
    fig, ax = plt.subplots(figsize=(7.2, 4.8), constrained_layout=True)
    gj.plot.operating_map(ds, ax=ax, title="neighboring_p2 (r = 21): basin stability of the smooth "
                          "N-1, 128 states per point; safe (white): ≥ 0.9")
    fig.savefig(FIG / "design_map_n2.png", dpi=130)
    plt.close(fig)


def _perfect_curves(pair, loads):
    """The period doubling of P-1 and the fold of the period-2 branch of the perfect pair at
    each load, in (ω_m, F_m)."""
    pd_pts, fold_pts = [], []
    for F in loads:
        p = pair.replace(Fm=F, delta_p=np.zeros(21), delta_g=np.zeros(26), omega_m=1.2e4)
        m = p.nondim()
        orb = gj.find_periodic_orbit(m, np.array([float(m.Fm) + 1.0, 0.0]), 1)
        br = gj.continue_orbit(m, orb, "Omega", 2.4, ds=0.02, ds_max=0.05)
        ev = json.loads(br.attrs["events"])
        pds = [i for i, e in enumerate(ev) if e["type"] == "period-doubling"]
        if not pds:
            continue
        scale = pair.omega_n  # ω_m = Ω ω_n
        pd_pts.append((ev[pds[0]]["param"] * scale, F))
        if len(pds) > 1:
            b2 = gj.switch_branch(m, br, pds[1], 1.0, ds=0.01, ds_max=0.04, max_points=120)
            folds = [e["param"] for e in json.loads(b2.attrs["events"]) if e["type"] == "fold"]
            if folds:
                fold_pts.append((min(folds) * scale, F))
    print("perfect pair: period doubling of P-1 at", [(round(a), b) for a, b in pd_pts],
          "fold of P-2 at", [(round(a), b) for a, b in fold_pts])
    curves = []
    if pd_pts:
        a = np.array(pd_pts)
        curves.append((a[:, 0], a[:, 1], "perfect pair: period doubling of P-1"))
    if fold_pts:
        a = np.array(fold_pts)
        curves.append((a[:, 0], a[:, 1], "perfect pair: fold of the P-2 branch"))
    return curves


def map_seed():
    pair = gj.presets.seed().replace(stiffness_harmonics=(0.3,))
    loads = np.linspace(150.0, 900.0, 8)
    ds = gj.operating_map(pair, {"omega_m": np.linspace(1.2e4, 2.4e4, 20), "Fm": loads},
                          ics=_states(64), progress=True)
    _summary(ds, "seed-like (kappa1 = 0.3, r = 546)")
    curves = _perfect_curves(pair, loads[::2])
    fig, ax = plt.subplots(figsize=(7.2, 4.8), constrained_layout=True)
    gj.plot.operating_map(ds, ax=ax, curves=curves,
                          title="seed-like pair (κ₁ = 0.3, 9/10 µm deviations, r = 546): smooth "
                          "motion's basin stability, 64 states per point")
    fig.savefig(FIG / "design_map_seed.png", dpi=130)
    plt.close(fig)


def tolerance():
    g = gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02,
                        thickness_allowance=(20e-6, 20e-6))
    pair = gj.GearPair.from_geometry(g, torque=80.0, speed=1.0, n_harmonics=1)
    ds = gj.tolerance_study(pair, ["perfect", 3, 5, 7, 9], 16, {"omega_m": 1.6 * pair.omega_n},
                            ics=_states(128), progress=True)
    for k, gr in enumerate(ds["grade"].values):
        print(f"class {gr}: r median {ds['r_median'].values[k]:.0f}, mean basin stability "
              f"{ds['mean_basin_stability'].values[k, 0]:.3f} ± "
              f"{np.nan_to_num(ds['mean_basin_stability_error'].values[k, 0]):.3f}, worst "
              f"{ds['worst_basin_stability'].values[k, 0]:.3f}, P(smooth only) "
              f"{ds['p_smooth_only'].values[k, 0]:.2f}, attractors per set "
              f"{ds['n_attractors'].values[k, :, 0][ds['finished'].values[k]].tolist()}")
    fig, ax = plt.subplots(figsize=(6.4, 4), constrained_layout=True)
    gj.plot.tolerance(ds, ax=ax, title="21/26 drawing, 80 N m, Ω = 1.6: 16 sets per class, "
                      "128 states each")
    fig.savefig(FIG / "design_tolerance.png", dpi=130)
    plt.close(fig)


if __name__ == "__main__":
    import sys

    FIG.mkdir(exist_ok=True)
    for name in sys.argv[1:] or ["map_n2", "map_seed", "tolerance"]:  # or a selection
        globals()[name]()
