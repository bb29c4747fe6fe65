"""Figures of docs/identification.md: fits of the two test cases of tests/test_fit.py
(forward contact; contact lost in every mesh) with the true deviations marked.

    python docs/make_identification_figures.py
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import gearjax as gj  # noqa: E402

OUT = Path(__file__).parent / "figures"
ZP, ZG, SKIP = 19, 21, 60
KAPPA, PHI = (0.25, 0.1), (0.3, -1.0)


def case(rms, Fm, name, title):
    pair = gj.GearPair(Zp=ZP, Zg=ZG, Fm=Fm, omega_m=8000.0, stiffness_harmonics=KAPPA,
                       stiffness_phases=PHI, te_harmonics=(1e-6,), te_phases=(0.5,),
                       delta_p=gj.pitch.random(ZP, rms, seed=1),
                       delta_g=gj.pitch.random(ZG, rms, seed=2))
    m = pair.nondim()
    rec = gj.synthetic_record(pair, [float(m.Fm) + 1.0, 0.0], SKIP + pair.r, 16, noise=0.2e-6,
                              seed=3)
    i = SKIP * 16
    rec = gj.TERecord(rec.t[i:] - rec.t[i], rec.values[i:], omega_m=rec.omega_m, first_mesh=SKIP)
    tpl = pair.replace(stiffness_harmonics=(KAPPA[0] / 2, 0.0), stiffness_phases=(0.0, 0.0),
                       delta_p=np.zeros(ZP), delta_g=np.zeros(ZG))
    f = gj.fit(rec, tpl, initial="template")
    print(name, f)
    print(f.summary().split("\n  ")[0])
    c = pair.delta_g.mean()
    e = np.concatenate([f.value("delta_p") - (pair.delta_p - c),
                        f.value("delta_g") - (pair.delta_g - c)])
    tr = np.concatenate([KAPPA, PHI, pair.delta_p - c, pair.delta_g - c])
    z = (f.table["value"].to_numpy() - tr) / f.table["se"].to_numpy()
    print(f"  deviations RMS error {np.sqrt(np.mean(e**2)) * 1e6:.4f} um, kappa error "
          f"{np.max(np.abs(f.value('stiffness_harmonics') - KAPPA)):.2e}, phi error "
          f"{np.max(np.abs(f.value('stiffness_phases') - PHI)):.2e} rad, within 3 sigma "
          f"{np.mean(np.abs(z) <= 3):.2f}, lost {f.contact_lost:.2f}, {f.wall_s:.1f} s")
    fig = gj.plot.fit(f, truth=pair)
    fig.suptitle(title, fontsize=10)
    fig.savefig(OUT / name, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    case(1e-6, 2000.0, "fit_forward.png",
         "forward contact: F_m = 2 kN, 1 μm rms deviations, 0.2 μm noise, one cycle (399 meshes)")
    case(3e-6, 30.0, "fit_rattle.png",
         "contact lost in every mesh: F_m = 30 N, 3 μm rms deviations, 0.2 μm noise")
