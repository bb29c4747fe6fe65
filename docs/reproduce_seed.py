"""Reproduce the seed method's Section 4 claims with gearjax (run by hand).

    python docs/reproduce_seed.py          # writes docs/figures/seed_*.png and seed_results.json

(i)   bifurcation diagram against Δk/k0 (κ1) on Σ_μ and Σ_M, perfect pair vs pitch deviation;
(ii)  the torque table: motion, contact loss and back-side impacts at low, medium, high load;
(iii) a frequency sweep, run-up against run-down: jumps and a hysteresis interval;
(iv)  the combination period r against ω_m;
(v)   §4.3: a desirable and an undesirable attractor coexisting, with their basins;
(vi)  §4.4: the dendrogram of attractors against ω_m, with the sweeps' hysteresis.
Everything printed or plotted comes from the tool's own classification and statistics.
docs/report_seed.md discusses the output.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import gearjax as gj  # noqa: E402
from gearjax import plot  # noqa: E402

OUT = Path(__file__).resolve().parent / "figures"


def counts(labels):
    lab, n = np.unique(np.asarray(labels), return_counts=True)
    return {str(k): int(v) for k, v in zip(lab, n)}


def claim_i(res):
    perfect = gj.presets.perfect_p2().nondim()
    pitch = gj.presets.neighboring_p2().nondim()  # r = 21
    kap = np.linspace(0.05, 0.5, 46)
    ics = 8
    d_perf = gj.bifurcation(perfect, "kappa1", kap, ics=ics, n_transient=400, n_keep=42)
    d_mic = gj.bifurcation(pitch, "kappa1", kap, ics=ics, n_transient=400, n_keep=84)
    d_mac = gj.bifurcation(pitch, "kappa1", kap, ics=ics, n_transient=400, n_keep=8, scale="macro")
    fig, axs = plt.subplots(1, 3, figsize=(16, 4.4), constrained_layout=True, sharey=True)
    plot.bifurcation(d_perf, ax=axs[0], title="perfect pair (r = 1): Σ_μ = Σ_M")
    plot.bifurcation(d_mic, ax=axs[1], title="1 μm pinion deviation (r = 21): micro section Σ_μ")
    plot.bifurcation(d_mac, ax=axs[2], title="1 μm pinion deviation (r = 21): macro section Σ_M")
    for ax in axs:
        ax.set_xlabel("Δk / k0 = κ1")
    fig.suptitle("Claim (i): bifurcation against the stiffness fluctuation, Ω = 2, ζ = 0.05, F̄ = "
                 "0.3")
    fig.savefig(OUT / "seed_i_kappa.png", dpi=110)
    plt.close(fig)
    rows = []
    for j, k in enumerate(kap):
        rows.append({"kappa1": float(k), "perfect": counts(d_perf["label"].values[j]),
                     "pitch": counts(d_mic["label"].values[j]),
                     "pitch_clusters": sorted(set(int(c) for c in d_mic["n_clusters"].values[j])),
                     "macro_distinct_points":
                         int(len(np.unique(np.round(d_mac["x"].values[j], 6))))})
    res["i"] = rows


def claim_ii(res):
    pair = gj.presets.seed()
    rows = []
    rng = np.random.default_rng(0)
    for Om in (0.5, 1.0, 2.0):
        for F in (30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0):
            p = pair.replace(Fm=F, omega_m=Om * pair.omega_n)
            m = p.nondim()
            x0 = float(m.Fm) + 1.0
            ys = jnp.asarray(np.stack([rng.uniform(x0 - 2, x0 + 2, 6), rng.uniform(-1, 1, 6)], 1))
            mo = gj.classify(m, ys, n_transient=1092, n_keep=2 * m.r)
            rows.append({"Omega": Om, "F_N": F, "labels": counts(mo.label),
                         "n_clusters": sorted(set(int(c) for c in mo.n_clusters)),
                         "cluster_spread_b": [round(float(s), 3) for s in
                                              np.unique(np.round(mo.cluster_spread, 3))],
                         "lost": round(float(np.mean(mo.contact[:, 1])), 3),
                         "back": round(float(np.mean(mo.contact[:, 2])), 3),
                         "impacts_per_mesh": round(float(np.mean(mo.impacts)), 3),
                         "lyapunov": [round(float(v), 3) for v in mo.lyapunov if np.isfinite(v)]})
            print("ii", rows[-1], flush=True)
    res["ii"] = rows


def claim_iii(res):
    rows = {}
    fig, axs = plt.subplots(1, 2, figsize=(13, 4.2), constrained_layout=True)
    for ax, name in zip(axs, ("perfect_p2", "neighboring_p2")):
        m = gj.presets.get(name).nondim()
        ds = gj.sweep(m, "Omega", np.linspace(1.5, 2.4, 46), "both", n_keep=2 * max(m.r, 21))
        plot.bifurcation(ds, ax=ax, title=f"{name}: run-up vs run-down")
        rows[name] = {"hysteresis": json.loads(ds.attrs["hysteresis"]),
                      "jumps_up": json.loads(ds.attrs["jumps_up"]),
                      "jumps_down": json.loads(ds.attrs["jumps_down"]),
                      "up": [str(s) for s in ds["label"].sel(direction="up").values],
                      "down": [str(s) for s in ds["label"].sel(direction="down").values],
                      "Omega": [float(v) for v in ds["Omega"].values]}
    fig.suptitle("Claim (iii): frequency sweeps (each value starts from the previous end state)")
    fig.savefig(OUT / "seed_iii_sweep.png", dpi=110)
    plt.close(fig)
    res["iii"] = rows


def claim_iv(res):
    pair = gj.presets.seed()
    rows = []
    for wm in (500.0, 1500.0, 3000.0, 1e4, 2e4):
        m = pair.replace(omega_m=wm).nondim()
        rows.append({"omega_m": wm, "r": m.r, "r_pair": pair.replace(omega_m=wm).r})
    res["iv"] = rows


def claim_v(res):
    """Coexisting attractors of neighboring_p2 at ω_m = 17 krad/s and their basins."""
    pair = gj.presets.neighboring_p2().replace(omega_m=1.7e4)
    m = pair.nondim()
    bds = gj.basins(m, x=(-2.0, 4.0, 90), v=(-2.0, 2.0, 90))
    gj.save(bds, OUT / "seed_v_basins.npz")
    fig, axs = plt.subplots(1, 2, figsize=(12.5, 4.6), constrained_layout=True,
                            gridspec_kw={"width_ratios": [1, 1.25]})
    plot.basins(bds, ax=axs[0], title="basins on Σ_M (states at mesh 0)")
    rows = []
    for a in range(bds.sizes["attractor"]):
        y = np.array([bds["points_x"].values[a, 0], bds["points_v"].values[a, 0]])
        mo = gj.classify(m, jnp.asarray(y), n_transient=0, n_keep=4 * m.r)
        tr = gj.simulate(m, y, 2 * m.r, samples_per_mesh=32)
        x = np.asarray(tr.x)
        c = np.asarray(mo.contact)
        rows.append({"label": str(bds["label"].values[a]), "fraction": float(bds["fraction"][a]),
                     "dte_amplitude_b": float(0.5 * (x.max() - x.min())),
                     "dte_range_um": [float(x.min() * pair.backlash / 2 * 1e6),
                                      float(x.max() * pair.backlash / 2 * 1e6)],
                     "contact_forward": float(c[0]), "contact_lost": float(c[1]),
                     "contact_back": float(c[2]), "impacts_per_mesh": float(mo.impacts)})
        if bds["fraction"].values[a] > 0.01:
            n = 3 * m.r
            axs[1].plot(np.asarray(tr.tau)[: 32 * n] / float(m.T), x[: 32 * n], lw=0.8,
                        label=f"{rows[-1]['label']} ({100 * rows[-1]['fraction']:.0f} % of the "
                        f"grid): lost contact {100 * c[1]:.0f} %, back side {100 * c[2]:.1f} %")
    axs[1].axhline(1, color="0.6", lw=0.5)
    axs[1].axhline(-1, color="0.6", lw=0.5)
    axs[1].set_xlabel("mesh")
    axs[1].set_ylabel("x̄ = x/b")
    axs[1].legend(fontsize=7)
    axs[1].set_title("the coexisting motions over 3 combination cycles (|x̄| < 1: no contact)",
                     fontsize=9)
    fig.suptitle("Claim (v), §4.3: neighboring_p2 at ω_m = 17 krad/s (Ω = 1.7, r = 21)")
    fig.savefig(OUT / "seed_v_coexist.png", dpi=110)
    plt.close(fig)
    res["v"] = {"attractors": rows, "shared_cells": int(bds.attrs["shared_cells"]),
                "basin_entropy": float(bds.attrs["basin_entropy"]),
                "boundary_basin_entropy": float(bds.attrs["boundary_basin_entropy"])}


def claim_vi(res):
    """The dendrogram of neighboring_p2 against ω_m (SI) with the run-up/run-down sweep."""
    pair = gj.presets.neighboring_p2()
    wm = np.linspace(1.0e4, 2.4e4, 57)
    tr = gj.track_attractors(pair, "omega_m", wm, ics=128, progress=True)
    sw = gj.sweep(pair, "omega_m", wm, "both", n_keep=2 * 21)
    gj.save(tr, OUT / "seed_vi_tracking.npz")
    fig, ax = plt.subplots(figsize=(8, 4.6), constrained_layout=True)
    plot.dendrogram(tr, sweep=sw, ax=ax, title="Claim (vi), §4.4: neighboring_p2 (r = 21), "
                    "attractors against ω_m from 128 states; sweep jumps as arrows")
    ax.set_ylim(0, 3.5)
    fig.savefig(OUT / "seed_vi_dendrogram.png", dpi=110)
    plt.close(fig)
    res["vi"] = {"events": json.loads(tr.attrs["events"]),
                 "hysteresis": json.loads(sw.attrs["hysteresis"]),
                 "jumps_up": json.loads(sw.attrs["jumps_up"]),
                 "jumps_down": json.loads(sw.attrs["jumps_down"]),
                 "coexisting": {f"{w:.0f}": [str(s) for s in tr["label"].values[i] if s]
                                for i, w in enumerate(wm)}}


def main():
    OUT.mkdir(exist_ok=True)
    res = {}
    t0 = time.perf_counter()
    import sys

    only = set(sys.argv[1:])  # e.g. "claim_ii" to rerun one part (keeps the others' results)
    if only and (OUT / "seed_results.json").exists():
        res = json.loads((OUT / "seed_results.json").read_text())
    for f in (claim_iv, claim_i, claim_iii, claim_ii, claim_v, claim_vi):
        if only and f.__name__ not in only:
            continue
        t = time.perf_counter()
        f(res)
        print(f"{f.__name__}: {time.perf_counter() - t:.1f} s", flush=True)
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    (OUT / "seed_results.json").write_text(json.dumps(res, indent=1))
    print(json.dumps({k: v for k, v in res.items() if k != "i"}, indent=1)[:6000])


if __name__ == "__main__":
    main()
