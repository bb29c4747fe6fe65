"""Figures of docs/continuation.md: the P-1 branch of preset perfect_p2 against Ω with its two
period doublings, and the period-2 branch switched on at the upper one down to its fold; the
dendrogram of the same range with those branches and a run-up/run-down sweep.

    python docs/make_continuation_figures.py
"""

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import gearjax as gj  # noqa: E402

m = gj.presets.perfect_p2().nondim().replace(Omega=1.2)
orb = gj.find_periodic_orbit(m, np.array([float(m.Fm) + 1.0, 0.0]), 1)
br = gj.continue_orbit(m, orb, "Omega", 2.6, ds=0.02, ds_max=0.05)
pd = [i for i, e in enumerate(json.loads(br.attrs["events"])) if e["type"] == "period-doubling"]
b2 = gj.switch_branch(m, br, pd[1], 1.0, ds=0.01, ds_max=0.04, max_points=200)
for b in (br, b2):
    print(b.sizes["point"], b.attrs["stop_reason"],
          [(e["type"], round(e["param"], 8)) for e in json.loads(b.attrs["events"])])
fig, ax = plt.subplots(figsize=(7, 4.4), constrained_layout=True)
gj.plot.branches(br, b2, ax=ax, labels=["P-1 (n = 1)", "P-2 (n = 2, from the upper doubling)"])
ax.set_title("preset perfect_p2: continuation in Ω; stable solid, unstable dashed", fontsize=9)
fig.savefig(Path(__file__).parent / "figures" / "continuation_p2.png", dpi=130)

# the dendrogram: attractors tracked over the same range from 256 random states, with the
# branches above and the run-up/run-down sweep's jumps
vals = np.linspace(1.0, 2.4, 71)
tr = gj.track_attractors(m, "Omega", vals, ics=256, progress=True)
sw = gj.sweep(m, "Omega", vals, n_transient=400)
gj.save(tr, Path(__file__).parent / "figures" / "dendrogram_p2.npz")
for e in json.loads(tr.attrs["events"]):
    print(e)
print("sweep jumps: up", sw.attrs["jumps_up"], "down", sw.attrs["jumps_down"], "hysteresis",
      sw.attrs["hysteresis"])
fig, ax = plt.subplots(figsize=(7.5, 4.6), constrained_layout=True)
gj.plot.dendrogram(tr, branches=[br, b2], sweep=sw, ax=ax)
ax.set_ylim(0, 3.5)
ax.set_xlim(0.97, 2.43)
ax.set_title("preset perfect_p2: attractors against Ω from 256 states (width ∝ basin fraction),\n"
             "continuation dashed where unstable, sweep jumps as arrows", fontsize=9)
fig.savefig(Path(__file__).parent / "figures" / "dendrogram_p2.png", dpi=130)
