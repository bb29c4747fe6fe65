"""Figures of docs/diagnosis.md: a damaged tooth found in an encoder record, and the cluster
signatures of a healthy and a damaged pair.

    python docs/make_diagnosis_figures.py     # about 2 minutes on two cores
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import gearjax as gj  # noqa: E402

OUT = Path(__file__).resolve().parent / "figures"
ZP, ZG = 19, 21
NOISE, SKIP = 0.2e-6, 60


def tooth():
    healthy = gj.GearPair(Zp=ZP, Zg=ZG, Fm=2000.0, omega_m=3000.0, stiffness_harmonics=(0.25, 0.1),
                          stiffness_phases=(0.3, -1.0), delta_p=gj.pitch.random(ZP, 1e-6, seed=1),
                          delta_g=gj.pitch.random(ZG, 1e-6, seed=2))
    damaged = healthy.replace(delta_p=healthy.delta_p + 3e-6 * (np.arange(ZP) == 7))
    m = healthy.nondim()
    rec = gj.synthetic_record(healthy, [float(m.Fm) + 1.0, 0.0], SKIP + healthy.r, 16,
                              noise=NOISE, seed=3)
    i = SKIP * 16
    rec = gj.TERecord(rec.t[i:] - rec.t[i], rec.values[i:], omega_m=rec.omega_m, first_mesh=SKIP)
    tpl = healthy.replace(stiffness_harmonics=(0.1, 0.0), stiffness_phases=(0.0, 0.0),
                          delta_p=np.zeros(ZP), delta_g=np.zeros(ZG))
    base = gj.fit(rec, tpl)
    e = gj.synthetic_encoders(damaged, healthy.r + 2, noise=NOISE, dropouts=0.02, seed=4,
                              n_transient=SKIP)
    enc = gj.TERecord.from_encoders(e["t"], e["theta_p"], e["theta_g"], base_radii=e["base_radii"],
                                    teeth=e["teeth"], tacho=e["tacho"], tacho_g=e["tacho_g"],
                                    samples_per_mesh=16)
    d = gj.diagnose(enc, base)
    print(d.summary().split("\n  ")[0])
    fig = gj.plot.diagnosis(d)
    fig.savefig(OUT / "diagnosis_tooth.png", dpi=110)
    plt.close(fig)


def signatures():
    pair = gj.presets.grouped_r3()
    y0 = gj.presets.initial_state(pair)
    dmg = pair.replace(delta_p=pair.delta_p + 4e-6 * (np.arange(pair.Zp) == 3))
    sigs = []
    for p in (pair, dmg):
        r = gj.synthetic_record(p, y0, 300 + 4 * dmg.r, 16, noise=0.01 * p.backlash / 2, seed=1)
        sigs.append(gj.signature(r, pair=p, n_transient=300))
        print(sigs[-1].summary())
    fig = gj.plot.signature(*sigs, labels=["healthy: grouped_r3 (deviations repeat every 3 teeth)",
                                           "pinion tooth 3 higher by 4 μm"])
    fig.set_size_inches(8.4, 3.8)
    fig.savefig(OUT / "diagnosis_signature.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    signatures()
    tooth()
