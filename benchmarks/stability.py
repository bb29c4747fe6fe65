"""Stability benchmark (run by hand): cost of the Lyapunov spectrum against plain iteration.

    python benchmarks/stability.py            # 4096 initial conditions x 1000 meshes
    python benchmarks/stability.py --quick    # smaller

Measures, in one run on the `chaos` preset (r = 1, Ω = 1.2): `gj.iterate` over the meshes
(last state only) and `gj.lyapunov_spectrum` (both exponents, renormalised every mesh, and
every 8 meshes) over the same meshes, from the same states; prints times, the ratio
(target <= 3), and the exponents found as a check (their sum must be -2ζ).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--meshes", type=int, default=1000)
    args = ap.parse_args()
    if args.quick:
        args.batch, args.meshes = 512, 200

    import jax
    import jax.numpy as jnp

    import gearjax as gj

    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; float64 = "
          f"{jax.config.jax_enable_x64}")
    m = gj.presets.chaos().nondim()
    B, N = args.batch, args.meshes
    rng = np.random.default_rng(0)
    ys = jnp.asarray(np.stack([rng.uniform(-2, 4, B), rng.uniform(-2, 2, B)], 1))
    ys = gj.iterate(m, ys, 300, last_only=True).y  # on the attractor

    def timed(fn):
        fn()  # compile
        t = time.perf_counter()
        out = fn()
        return time.perf_counter() - t, out

    t_it, _ = timed(lambda: gj.iterate(m, ys, N, start=300, last_only=True).y.block_until_ready())
    t_l1, L1 = timed(lambda: gj.lyapunov_spectrum(m, ys, N, transient=0, start=300))
    t_l8, L8 = timed(lambda: gj.lyapunov_spectrum(m, ys, N, transient=0, start=300,
                                                   renormalise_every=8 if N % 8 == 0 else 1))
    t_ll, LL = timed(lambda: gj.largest_lyapunov(m, ys, N, transient=0, start=300))
    lam = np.nanmedian(L1.exponents, axis=0)
    print(f"\nchaos preset, batch {B} x {N} meshes")
    print(f"{'gj.iterate (last state only)':52s} {t_it:8.2f} s")
    print(f"{'gj.lyapunov_spectrum, both, renormalise every mesh':52s} {t_l1:8.2f} s   "
          f"ratio {t_l1 / t_it:5.2f} (target <= 3)")
    print(f"{'gj.lyapunov_spectrum, both, renormalise every 8':52s} {t_l8:8.2f} s   ratio "
          f"{t_l8 / t_it:5.2f}")
    print(f"{'gj.largest_lyapunov, renormalise every mesh':52s} {t_ll:8.2f} s   ratio "
          f"{t_ll / t_it:5.2f}")
    print(f"median exponents {lam} per unit tau; max |sum + 2 zeta| = "
          f"{np.nanmax(np.abs(L1.exponents.sum(1) + 2 * float(m.zeta))):.2e}; "
          f"median error {np.nanmedian(L1.error[:, 0]):.2e}; "
          "max |lambda_1(every 8) - lambda_1(every 1)| = "
          f"{np.nanmax(np.abs(L8.exponents[:, 0] - L1.exponents[:, 0])):.1e}; status ok "
          f"{int(np.sum(L1.status == 0))}/{B}")


if __name__ == "__main__":
    main()
