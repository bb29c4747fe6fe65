"""Identification benchmark (issue 11): recovery error and wall time of gj.fit.

A 19/21-tooth pair (40 pitch deviations, r = 399 meshes) with two stiffness harmonics
(κ_n, φ_n: 4 parameters), records from gj.synthetic_record at 16 samples per mesh, fits
started from zero deviations and half the true κ_1 (``initial="template"``):

- noise 0, 0.1, 0.5, 1 μm at one combination cycle;
- record length ¼, 1 and 2 combination cycles at 0.2 μm;
- both in forward contact (F_m = 2 kN, 1 μm rms deviations) and, at one cycle, losing
  contact in every mesh (F_m = 30 N, 3 μm rms deviations: rattling with back-side impacts);
- the smoothed-switch path (reverse mode, widths 0.1 → 0.01 b) against the exact one: the
  bias of the fitted values in units of their standard errors.

Baselines measured in the same run: the first guess (no optimisation) for the recovery
error, and the 2-minute target for the wall time. Each shape compiles once; the first fit
of a shape includes its compilation and is reported separately.

    python benchmarks/identification.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import gearjax as gj

ZP, ZG = 19, 21
KAPPA, PHI = (0.25, 0.1), (0.3, -1.0)
SKIP = 60


def truth(rms, Fm):
    return gj.GearPair(Zp=ZP, Zg=ZG, Fm=Fm, omega_m=8000.0, stiffness_harmonics=KAPPA,
                       stiffness_phases=PHI, delta_p=gj.pitch.random(ZP, rms, seed=1),
                       delta_g=gj.pitch.random(ZG, rms, seed=2))


def record(pair, n_meshes, noise, seed=3):
    m = pair.nondim()
    rec = gj.synthetic_record(pair, [float(m.Fm) + 1.0, 0.0], SKIP + n_meshes, 16, noise=noise,
                              seed=seed)
    i = SKIP * 16
    return gj.TERecord(rec.t[i:] - rec.t[i], rec.values[i:], omega_m=rec.omega_m, first_mesh=SKIP)


def template(pair):
    return pair.replace(stiffness_harmonics=(KAPPA[0] / 2, 0.0), stiffness_phases=(0.0, 0.0),
                        delta_p=np.zeros(ZP), delta_g=np.zeros(ZG))


def errors(pair, dp, dg, kappa, phi):
    c = pair.delta_g.mean()
    e = np.concatenate([dp - (pair.delta_p - c), dg - (pair.delta_g - c)])
    return (float(np.sqrt(np.mean(e**2))), float(np.max(np.abs(np.asarray(kappa) - KAPPA))),
            float(np.max(np.abs(np.angle(np.exp(1j * (np.asarray(phi) - PHI)))))))


def coverage(pair, f):
    c = pair.delta_g.mean()
    tr = np.concatenate([KAPPA, PHI, pair.delta_p - c, pair.delta_g - c])
    z = (f.table["value"].to_numpy() - tr) / f.table["se"].to_numpy()
    return float(np.mean(np.abs(z) <= 3)) if np.all(np.isfinite(z)) else float("nan")


def run(pair, n_meshes, noise, label, **kw):
    rec = record(pair, n_meshes, noise)
    g = gj.first_guess(rec, template(pair))
    e0 = errors(pair, g.delta_p, g.delta_g, g.stiffness_harmonics, g.stiffness_phases)
    t0 = time.perf_counter()
    f = gj.fit(rec, template(pair), initial="template", **kw)
    wall = time.perf_counter() - t0
    e = errors(pair, f.value("delta_p"), f.value("delta_g"), f.value("stiffness_harmonics"),
               f.value("stiffness_phases"))
    cov = coverage(pair, f)
    print(f"{label:<34s} dev {e[0] * 1e6:7.4f} um (guess {e0[0] * 1e6:6.3f}, "
          f"x{e0[0] / max(e[0], 1e-30):8.1f})  kappa {e[1]:.2e}  phi {e[2]:.2e} rad  3-sigma "
          f"{cov:5.2f}  conv {f.converged!s:5s}  it {f.iterations:3d}  {wall:6.1f} s "
          f"({wall / 120:.2f} of 2 min)  lost {f.contact_lost:.2f}",
          flush=True)
    return f, wall


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="one cycle, noise 0.2 um, and the "
                    "smoothed-switch comparison only")
    args = ap.parse_args()
    fwd = truth(1e-6, 2000.0)
    r = fwd.r
    print(f"pair {ZP}/{ZG} teeth, r = {r} meshes, 16 samples per mesh, {ZP + ZG} deviations "
          f"+ 4 stiffness parameters; errors gauge-fixed (sum of delta_g = 0)")
    print("-- forward contact, one cycle, against noise (first fit includes compilation)")
    f_ref, _ = run(fwd, r, 0.2e-6, "noise 0.2 um (compile + fit)")
    if not args.quick:
        for noise in (0.0, 0.1e-6, 0.5e-6, 1e-6):
            run(fwd, r, noise, f"noise {noise * 1e6:.1f} um")
        print("-- forward contact, 0.2 um, against record length (each length compiles)")
        for frac, n in (("1/4", r // 4), ("2", 2 * r)):
            run(fwd, n, 0.2e-6, f"{frac} cycle ({n} meshes, compile + fit)")
        print("-- losing contact in every mesh (F_m = 30 N, 3 um deviations), one cycle")
        rat = truth(3e-6, 30.0)
        run(rat, r, 0.2e-6, "rattling, noise 0.2 um")
        run(rat, r, 1e-6, "rattling, noise 1 um")
    for name, pair, ref in (("forward contact", fwd, f_ref), ("rattling", truth(3e-6, 30.0), None)):
        print(f"-- smoothed switch (reverse mode) against exact (forward mode), {name}, one cycle, "
              "0.2 um")
        if ref is None:
            ref, _ = run(pair, r, 0.2e-6, f"exact, {name}")
        rec = record(pair, r, 0.2e-6)
        t0 = time.perf_counter()
        sm = gj.fit(rec, template(pair), initial="template", gradient="smooth")
        wall = time.perf_counter() - t0
        bias = ((sm.table["value"].to_numpy() - ref.table["value"].to_numpy())
                / ref.table["se"].to_numpy())
        e = errors(pair, sm.value("delta_p"), sm.value("delta_g"), sm.value("stiffness_harmonics"),
                   sm.value("stiffness_phases"))
        print(f"smooth, {name}: bias against exact max {np.max(np.abs(bias)):.2f} sigma, rms "
              f"{np.sqrt(np.mean(bias**2)):.2f} sigma; dev error {e[0] * 1e6:.4f} um, kappa "
              f"{e[1]:.2e}, phi {e[2]:.2e}; {wall:.1f} s; exact loss {loss(sm, pair):.4g} against "
              f"{loss(ref, pair):.4g} at the exact optimum; converged {sm.converged}", flush=True)


def loss(f, pair):
    """½ Σ r² in units of b (the exact switch: Fit.residual always is)."""
    return 0.5 * float(np.nansum((f.residual / (pair.backlash / 2)) ** 2))


if __name__ == "__main__":
    main()
