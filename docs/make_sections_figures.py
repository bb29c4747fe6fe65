"""Figures of docs/sections.md (run by hand: python docs/make_sections_figures.py).

Writes docs/figures/sections_p2_vs_n2.png (the perfect pair's P-2 against the same pair's
N-2 with pitch deviation), docs/figures/sections_grouped.png (grouped patterns, r = 3 and
r = 6) and docs/figures/identification_chaos.png.
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402, F401

import gearjax as gj  # noqa: E402
from gearjax import plot  # noqa: E402

OUT = Path(__file__).resolve().parent / "figures"


def classify(name):
    pair = gj.presets.get(name)
    m = pair.nondim()
    return m, gj.classify(m, jnp.asarray(gj.presets.initial_state(pair)))


def main():
    OUT.mkdir(exist_ok=True)
    fig, axs = plt.subplots(1, 3, figsize=(14, 4), constrained_layout=True)
    for ax, name in zip(axs[:2], ("perfect_p2", "neighboring_p2")):
        m, mo = classify(name)
        plot.motion(mo, m, si=True, ax=ax, title=f"{name}: {plot.verdict(mo, multiline=True)}")
        print(name, "|", plot.verdict(mo), "| spread", float(mo.cluster_spread))
    m, mo = classify("neighboring_p2")
    traj = gj.simulate(m, jnp.asarray(mo.points[0]), 546, 32, start=mo.first)
    plot.spectrum(gj.spectrum(traj, m, si=True), ax=axs[2], max_order=1.2,
                  centres=[0.0, 0.5, 1.0])
    axs[2].set_title("neighboring_p2\nDTE spectrum over 546 meshes (Hann)", fontsize=9)
    fig.savefig(OUT / "sections_p2_vs_n2.png", dpi=110)
    plt.close(fig)

    fig, axs = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for ax, name in zip(axs, ("grouped_r3", "grouped_r6")):
        m, mo = classify(name)
        plot.motion(mo, m, ax=ax, title=f"{name}: {plot.verdict(mo, multiline=True)}")
        print(name, "|", plot.verdict(mo))
    fig.savefig(OUT / "sections_grouped.png", dpi=110)
    plt.close(fig)

    m, mo = classify("chaos")
    mo = gj.classify(m, jnp.asarray(gj.presets.initial_state(gj.presets.chaos())), n_keep=1024)
    traj = gj.simulate(m, jnp.asarray(mo.points[0]), 256, 32, start=mo.first)
    fig = plot.identification(mo, traj, gj.spectrum(traj, m), m)
    fig.savefig(OUT / "identification_chaos.png", dpi=110)
    plt.close(fig)
    print("chaos |", plot.verdict(mo))


if __name__ == "__main__":
    main()
