"""Run iterate, classify, Lyapunov, bifurcation and basins, and save the results: the test
runs it once with one CPU device and once with two (XLA_FLAGS set by the caller) and
compares the files. Small sizes: it is compiled twice. With a second argument ``quick``
only the engine and a bifurcation diagram (the default suite's check)."""

import sys

import jax
import numpy as np

import gearjax as gj

out = sys.argv[1]
quick = len(sys.argv) > 2 and sys.argv[2] == "quick"  # the engine and a diagram only
m = gj.presets.perfect_p2().nondim()
rng = np.random.default_rng(3)
ys = np.stack([rng.uniform(-1, 3, 13), rng.uniform(-1, 1, 13)], 1)  # 13: not a multiple of 2
it = gj.iterate(m, ys, 30)
ds = gj.bifurcation(m, "Omega", [1.5, 1.8, 2.2], ics=ys[:5], n_transient=60, n_keep=16,
                    lyapunov=False)
res = dict(devices=len(jax.devices()), iterate_y=np.asarray(it.y),
           iterate_status=np.asarray(it.status), iterate_contact=np.asarray(it.contact),
           bif_x=ds["x"].values, bif_label=ds["label"].values.astype(str))
if quick:
    np.savez(out, **res)
    sys.exit(0)
mo = gj.classify(m.replace(Omega=1.8), ys, n_transient=100, n_keep=16, lyapunov=True,
                 lyapunov_meshes=40)
bs = gj.basins(m.replace(Omega=1.8), x=(-1, 3, 5), v=(-1, 1, 3), section="micro", max_meshes=400,
               lyapunov_meshes=64, chaos_steps=64)
np.savez(out, **res, classify_label=np.asarray(mo.label).astype(str),
         classify_points=np.asarray(mo.points), classify_lyapunov=np.asarray(mo.lyapunov),
         basin=bs["basin"].values, basin_label=bs["label"].values.astype(str))
