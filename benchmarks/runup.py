"""Run-up benchmark (run by hand; a fresh process with an empty compilation cache).

    python benchmarks/runup.py            # five rates over Ω 1.1–2.3, perfect_p2 and neighboring_p2
    python benchmarks/runup.py --quick    # two rates

`gj.run_up` at dΩ/dτ = 1e-3, 3e-4, 1e-4, 3e-5, 1e-5 (120 to 12,000 meshes). Baseline in the
same run: scipy's DOP853 (rtol 1e-10, atol 1e-12) on the same equation in τ with the phase
φ(τ) = Ω₀τ + rate τ²/2 in closed form and δ_k switched at the mesh boundaries, timed on
the fastest rate's run and scaled by the meshes of each run; the two runs' final states
compared.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from _cold import answer, cold_child


def _model(name):
    import gearjax as gj

    return gj, (gj.presets.perfect_p2() if name == "perfect_p2" else gj.presets.neighboring_p2()).nondim()


def _tool(name, rates):
    gj, m = _model(name)
    out = []
    for rate in rates:
        t = time.perf_counter()
        ds = gj.run_up(m, (1.1, 2.3), rate)
        out.append({"rate": rate, "time": time.perf_counter() - t, "meshes": int(ds.sizes["mesh"]),
                    "jumps": json.loads(ds.attrs["jumps"]),
                    "y0": [float(ds["x"].values[0, 0]), float(ds["v"].values[0, 0])],
                    "end": [float(ds["x"].values[-1, 0]), float(ds["v"].values[-1, 0])],
                    "k0": int(ds["mesh"].values[0])})
    return out


def _scipy(name, rate, y0, k0, n):
    from scipy.integrate import solve_ivp

    gj, m = _model(name)
    kap, ph = np.asarray(m.kappa), np.asarray(m.phi)
    dp, dg = np.asarray(m.delta_p), np.asarray(m.delta_g)
    Zp, Zg, z, F = len(dp), len(dg), float(m.zeta), float(m.Fm)
    O0 = 1.1

    def phase(t):
        return O0 * t + 0.5 * rate * t * t

    def rhs(t, y, delta):
        p = phase(t) + 2 * np.pi * k0
        k = 1 + np.sum(kap * np.cos(np.arange(1, len(kap) + 1) * p + ph))
        u = y[0] - delta
        return [y[1], F - 2 * z * y[1] - k * (u - np.clip(u, -1, 1))]

    y = np.asarray(y0, float)
    t = time.perf_counter()
    t0 = 0.0
    for j in range(n - 1):  # mesh k0 + j: from φ = 2πj to 2π(j + 1) (relative)
        a = rate / 2
        t1 = (-O0 + np.sqrt(O0 * O0 + 4 * a * 2 * np.pi * (j + 1))) / (2 * a)
        kk = k0 + j
        delta = dp[kk % Zp] - dg[kk % Zg]
        y = solve_ivp(rhs, (t0, t1), y, method="DOP853", rtol=1e-10, atol=1e-12, args=(delta,)).y[:, -1]
        t0 = t1
    return time.perf_counter() - t, y.tolist()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--child", nargs=2)
    a = ap.parse_args()
    if a.child:
        return answer(a.child, {"tool": _tool, "scipy": _scipy})
    rates = [1e-3, 1e-4] if a.quick else [1e-3, 3e-4, 1e-4, 3e-5, 1e-5]
    for name in ("perfect_p2", "neighboring_p2"):
        runs = cold_child(__file__, "tool", name, rates)
        fast = runs[0]
        base_t, base_end = cold_child(__file__, "scipy", name, fast["rate"], fast["y0"], fast["k0"], fast["meshes"])
        per_mesh = base_t / fast["meshes"]
        print(f"{name}: run-ups over Ω 1.1–2.3 (the first includes compilation):")
        for r in runs:
            est = per_mesh * r["meshes"]
            print(f"  rate {r['rate']:.0e}: {r['meshes']:6d} meshes, gj.run_up {r['time']:7.2f} s, "
                  f"scipy DOP853 {est:8.1f} s (x{est / r['time']:.1f}), jumps at Ω {np.round(r['jumps'], 3).tolist()}")
        print(f"  end state, rate {fast['rate']:.0e}: gj.run_up {np.round(fast['end'], 8).tolist()}, "
              f"scipy {np.round(base_end, 8).tolist()}, difference "
              f"{np.max(np.abs(np.subtract(fast['end'], base_end))):.1e}")


if __name__ == "__main__":
    main()
