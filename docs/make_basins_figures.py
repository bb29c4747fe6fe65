"""Figures of docs/basins.md (run by hand: python docs/make_basins_figures.py).

Writes docs/figures/basins_bistable.png (brute force and cell mapping of preset
`bistable`, 200 × 200), docs/figures/basins_n2.png (`neighboring_p2` at Ω = 1.7, r = 21,
256 × 256, macro section) and docs/figures/basins_duffing.png (the Duffing oscillator
through gj.ForcedSystem, 200 × 200), and prints the attractors and metrics of each.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import gearjax as gj  # noqa: E402
from gearjax import plot  # noqa: E402

OUT = Path(__file__).resolve().parent / "figures"


def report(name, ds):
    print(f"{name}: {ds.attrs['method']} in {ds.attrs['wall_time_s']:.1f} s; "
          + ", ".join(f"{ds['label'].values[a]} {100 * float(ds['fraction'][a]):.2f} %"
                      for a in range(ds.sizes["attractor"]))
          + f"; S_b {ds.attrs['basin_entropy']:.3f}, "
          f"S_bb {ds.attrs['boundary_basin_entropy']:.3f}, "
          f"alpha {ds.attrs['uncertainty_exponent']:.3f} ± "
          f"{ds.attrs['uncertainty_exponent_error']:.3f}"
          + (f", boundary cells {100 * ds.attrs['boundary_fraction']:.1f} %"
             if "boundary_fraction" in ds.attrs else ""))


def main():
    OUT.mkdir(exist_ok=True)
    m = gj.presets.bistable().nondim()
    grid = dict(x=(-2.0, 4.0, 200), v=(-2.0, 2.0, 200))
    ds = gj.basins(m, **grid)
    dc = gj.basins(m, **grid, method="cell")
    report("bistable brute", ds)
    report("bistable cell", dc)
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    plot.basins(ds, ax=axs[0], title="preset 'bistable' (Ω = 1.7, r = 1): brute force")
    plot.basins(dc, ax=axs[1], title=f"cell mapping ({100 * dc.attrs['boundary_fraction']:.0f} % "
                "boundary cells redone by brute force)")
    fig.savefig(OUT / "basins_bistable.png", dpi=110)
    plt.close(fig)

    n2 = gj.basins(gj.presets.neighboring_p2().replace(omega_m=1.7e4).nondim(),
                   x=(-2.0, 4.0, 256), v=(-2.0, 2.0, 256))
    report("neighboring_p2 at Omega 1.7", n2)
    fig, ax = plt.subplots(figsize=(6.4, 4.8), constrained_layout=True)
    plot.basins(n2, ax=ax, title="'neighboring_p2' at Ω = 1.7 (r = 21): Σ_M basins of N-1 and N-2")
    fig.savefig(OUT / "basins_n2.png", dpi=110)
    plt.close(fig)

    def duff(t, y, a):
        return jnp.stack([y[1], -0.15 * y[1] + y[0] - y[0] ** 3 + 0.2 * jnp.cos(t)])

    fs = gj.ForcedSystem(duff, 2 * np.pi, None, steps_per_period=64, name="duffing")
    du = gj.basins(fs, x=(-2.2, 2.2, 200), v=(-2.2, 2.2, 200))
    report("duffing", du)
    fig, ax = plt.subplots(figsize=(6.4, 4.8), constrained_layout=True)
    plot.basins(du, ax=ax, title="Duffing x'' + 0.15x' − x + x³ = 0.2 cos t (stroboscopic map)")
    fig.savefig(OUT / "basins_duffing.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
