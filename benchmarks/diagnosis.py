"""Diagnosis benchmark (issue 28): a damaged tooth found from one combination cycle, and what it
costs against the fit it is built on.

A 19/21-tooth pair (r = 399 meshes) at ω_m = 3000 rad/s, F_m = 2 kN, two stiffness harmonics,
1 μm rms pitch deviations; pinion tooth 7 of the damaged pair is 3 μm higher. Noise 0.2 μm.
The baseline is a fit of a healthy record of one combination cycle (saved, `gj.Fit.load`).

Cases, each in a fresh process with an empty compilation cache (compilation included) and
then again warm in the same process:

1. **fit** (the baseline of the timing): `gj.fit` of the damaged record (one combination
   cycle, uniform samples), from the baseline pair;
2. **diagnose**: `gj.diagnose(record, baseline)` of the same record (the fit, the covariances,
   the reference teeth, Holm);
3. **encoders**: the damaged pair through encoders with a ±1 % speed wander and 2 % dropouts
   (`gj.synthetic_encoders`), order-tracked (`TERecord.from_encoders`) and diagnosed.

Reported: wall times and the ratio diagnose / fit; the change found at tooth 7 against the
true 3 μm, the teeth flagged, the deviation accuracy of the encoder record against the
uniform one (each gear's common offset removed).

    python benchmarks/diagnosis.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _cold import cold_child  # noqa: E402

ZP, ZG = 19, 21
KAPPA, PHI = (0.25, 0.1), (0.3, -1.0)
NOISE, SKIP, DAMAGE = 0.2e-6, 60, 3e-6


def pairs():
    import gearjax as gj

    healthy = gj.GearPair(Zp=ZP, Zg=ZG, Fm=2000.0, omega_m=3000.0, stiffness_harmonics=KAPPA,
                          stiffness_phases=PHI, delta_p=gj.pitch.random(ZP, 1e-6, seed=1),
                          delta_g=gj.pitch.random(ZG, 1e-6, seed=2))
    return healthy, healthy.replace(delta_p=healthy.delta_p + DAMAGE * (np.arange(ZP) == 7))


def uniform(pair, seed, n_meshes):
    import gearjax as gj

    m = pair.nondim()
    rec = gj.synthetic_record(pair, [float(m.Fm) + 1.0, 0.0], SKIP + n_meshes, 16, noise=NOISE,
                              seed=seed)
    i = SKIP * 16
    return gj.TERecord(rec.t[i:] - rec.t[i], rec.values[i:], omega_m=rec.omega_m, first_mesh=SKIP)


def encoders(pair, seed, n_meshes):
    import gearjax as gj

    e = gj.synthetic_encoders(pair, n_meshes + 2, noise=NOISE, dropouts=0.02, seed=seed,
                              n_transient=SKIP)
    return gj.TERecord.from_encoders(e["t"], e["theta_p"], e["theta_g"], base_radii=e["base_radii"],
                                     teeth=e["teeth"], tacho=e["tacho"], tacho_g=e["tacho_g"],
                                     samples_per_mesh=16)


def centred_error(fit, pair):
    ep = fit.value("delta_p") - pair.delta_p
    eg = fit.value("delta_g") - pair.delta_g
    return float(np.sqrt(np.mean(np.concatenate([ep - ep.mean(), eg - eg.mean()]) ** 2)))


def run_case(kind, base_dir, n_meshes):
    """One case; returns (wall s, a dict of results)."""
    import gearjax as gj

    base = gj.Fit.load(base_dir)
    _, damaged = pairs()
    if kind == "fit":
        rec = uniform(damaged, 4, n_meshes)
        t0 = time.perf_counter()
        f = gj.fit(rec, base.pair)
        wall = time.perf_counter() - t0
        return wall, {"error": centred_error(f, damaged), "converged": bool(f.converged)}
    if kind == "diagnose":
        rec = uniform(damaged, 4, n_meshes)
    else:
        t0 = time.perf_counter()
        rec = encoders(damaged, 4, n_meshes)
        t_enc = time.perf_counter() - t0
    t0 = time.perf_counter()
    d = gj.diagnose(rec, base)
    wall = time.perf_counter() - t0
    row = d.table.loc["delta_p[7]"]
    out = {"flagged": list(d.changed.index), "change": float(row["change"]),
           "se": float(row["se"]), "sentence": d.sentence,
           "error": centred_error(d.current, damaged)}
    if kind == "encoders":
        out.update(encoders_s=t_enc, speed=rec.speed_fluctuation, missing=rec.missing)
    return wall, out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="a quarter cycle (shapes only)")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        kind, rest = args.child
        base_dir, n_meshes = json.loads(rest)
        wall, res = run_case(kind, base_dir, n_meshes)
        wall2, _ = run_case(kind, base_dir, n_meshes)  # warm: compiled, same process
        print(json.dumps({"cold": wall, "warm": wall2, **res}))
        return
    import gearjax as gj

    healthy, _ = pairs()
    n = healthy.r // 4 if args.quick else healthy.r
    tmp = Path(tempfile.mkdtemp(prefix="gjdiag_"))
    tpl = healthy.replace(stiffness_harmonics=(0.1, 0.0), stiffness_phases=(0.0, 0.0),
                          delta_p=np.zeros(ZP), delta_g=np.zeros(ZG))
    t0 = time.perf_counter()
    base = gj.fit(uniform(healthy, 3, n), tpl)
    print(f"baseline fit of the healthy record ({n} meshes): {time.perf_counter() - t0:.1f} s, "
          f"s = {base.sigma * 1e6:.3f} um, deviation error "
          f"{centred_error(base, healthy) * 1e6:.4f} um")
    base.save(tmp / "base")
    res = {k: cold_child(__file__, k, str(tmp / "base"), n)
           for k in ("fit", "diagnose", "encoders")}
    f, d, e = res["fit"], res["diagnose"], res["encoders"]
    print(f"\n{'case':<36s} {'cold s':>8s} {'warm s':>8s}")
    print(f"{'fit (the baseline)':<36s} {f['cold']:8.1f} {f['warm']:8.1f}")
    print(f"{'diagnose, uniform record':<36s} {d['cold']:8.1f} {d['warm']:8.1f}")
    print(f"{'diagnose, encoder record':<36s} {e['cold']:8.1f} {e['warm']:8.1f}   "
          f"(+ encoders and order tracking {e['encoders_s']:.1f} s)")
    print(f"ratio diagnose / fit: cold {d['cold'] / f['cold']:.2f}, warm "
          f"{d['warm'] / f['warm']:.2f}")
    for name, r in (("uniform", d), ("encoders", e)):
        print(f"\n{name}: flagged {r['flagged']}; tooth 7 change {r['change'] * 1e6:+.4f} ± "
              f"{r['se'] * 1e6:.4f} um (true +{DAMAGE * 1e6:.1f}; "
              f"{(r['change'] - DAMAGE) / r['se']:+.2f} se)")
        print(f"  {r['sentence']}")
    print(f"\ndeviation accuracy (rms, each gear's offset removed): uniform {d['error'] * 1e6:.4f} "
          f"um, encoders ±{100 * e['speed']:.2f} % speed, {e['missing']} missing samples: "
          f"{e['error'] * 1e6:.4f} um (ratio {e['error'] / d['error']:.2f})")


if __name__ == "__main__":
    main()
