"""GPU benchmark (run by hand, where a GPU is present): the engine, a bifurcation diagram
and the basins' device-resident runner (brute-force basins of the bistable pair, and
`gj.basin_fractions` of a five-attractor Duffing from random states) in float64 and in
float32, and what float32 costs in accuracy (map differences, labels that change).

    python benchmarks/gpu.py            # also: python benchmarks/engine.py --gpu
    python benchmarks/gpu.py --quick

Without a GPU it says so and stops (exit status 0): the project never depends on one.
float32 runs in a subprocess with ``GEARJAX_X64=0`` (x64 is fixed when JAX starts). The
accuracy loss is measured against the float64 run on the same states: the largest
difference after one mesh (the map itself) and after 10 meshes, in units of b.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np


def _worker(quick):
    import jax
    import jax.numpy as jnp

    import gearjax as gj

    dtype = jnp.result_type(float)
    m = gj.presets.seed().nondim()
    B, N = (4096, 20) if quick else (65536, 100)
    rng = np.random.default_rng(0)
    ys = jnp.asarray(np.stack([rng.uniform(-1, 3, B), rng.uniform(-1, 1, B)], 1), dtype)
    run = jax.jit(lambda y: gj.iterate(m, y, N, last_only=True).y)
    t = time.perf_counter()
    run(ys).block_until_ready()
    compile_s = time.perf_counter() - t
    ts = []
    for _ in range(3):
        t = time.perf_counter()
        run(ys).block_until_ready()
        ts.append(time.perf_counter() - t)
    one = np.asarray(gj.iterate(m, ys[:1024], 1, last_only=True).y, float)
    ten = np.asarray(gj.iterate(m, ys[:1024], 10, last_only=True).y, float)
    p2 = gj.presets.perfect_p2().nondim()
    vals = np.linspace(1.5, 2.5, 40 if quick else 400)
    t = time.perf_counter()
    ds = gj.bifurcation(p2, "Omega", vals, ics=16, n_transient=300, n_keep=64)
    t_bif = time.perf_counter() - t
    # the runner: no host round trip per step (one device call per candidate step)
    n = 100 if quick else 400
    bm = gj.presets.bistable().nondim()
    t = time.perf_counter()
    bs = gj.basins(bm, x=(-2.0, 4.0, n), v=(-2.0, 2.0, n),
                   settings=gj.RunnerSettings(batch=4096 if not quick else 1024))
    t_bas = time.perf_counter() - t
    lab = bs["label"].values[np.clip(bs["basin"].values, 0, None)]

    def duff(t, y, a):
        return jnp.stack([y[1], -0.08 * y[1] - y[0] ** 3 + 0.2 * jnp.cos(t)])

    fs = gj.ForcedSystem(duff, 2 * np.pi, None, name="duffing5")
    k = 10_000 if quick else 200_000
    ics = np.stack([rng.uniform(-3, 3, k), rng.uniform(-3, 3, k)], 1)
    t = time.perf_counter()
    fr = gj.basin_fractions(fs, ics, settings=gj.RunnerSettings(batch=4096))
    t_fr = time.perf_counter() - t
    return {"platform": jax.devices()[0].platform, "device": str(jax.devices()[0]),
            "dtype": str(dtype), "rate": B * N / float(np.median(ts)), "compile": compile_s,
            "one": one.tolist(), "ten": ten.tolist(), "bifurcation_s": t_bif,
            "labels": ds["label"].values.astype(str).tolist(),
            "basins_s": t_bas, "basins_n": n, "basin_labels": lab.astype(str).tolist(),
            "fractions_s": t_fr, "fractions_n": k, "integrator": fr.attrs.get("integrator", ""),
            "fractions": sorted(fr["fraction"].values.tolist(), reverse=True)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(_worker(args.quick)))
        return 0
    import jax

    platforms = {d.platform for d in jax.devices()}
    if "gpu" not in platforms:
        print(f"no GPU present (jax {jax.__version__} sees {sorted(platforms)}): nothing to "
              "measure here; run this on a machine with a GPU and jax[cuda12] installed")
        return 0
    res = {}
    for name, x64 in (("float64", "1"), ("float32", "0")):
        env = dict(os.environ, GEARJAX_X64=x64)
        cmd = [sys.executable, __file__, "--worker"] + (["--quick"] if args.quick else [])
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
        res[name] = json.loads(out.strip().splitlines()[-1])
    a, b = res["float64"], res["float32"]
    print(f"device: {a['device']}")
    print(f"{'':10s} {'traj-meshes/s':>14s} {'compile s':>10s} {'bifurcation s':>14s}")
    for name in ("float64", "float32"):
        r = res[name]
        print(f"{name:10s} {r['rate']:14.4g} {r['compile']:10.2f} {r['bifurcation_s']:14.2f}")
    e1 = float(np.nanmax(np.abs(np.array(a["one"]) - np.array(b["one"]))))
    e10 = float(np.nanmax(np.abs(np.array(a["ten"]) - np.array(b["ten"]))))
    lab = np.array(a["labels"]) != np.array(b["labels"])
    print(f"float32 / float64 speed: {b['rate'] / a['rate']:.2f}x")
    print(f"float32 accuracy loss against float64: {e1:.2e} after one mesh, {e10:.2e} after 10 "
          f"meshes (units of b; the float64 engine is ~1e-12)")
    print(f"bifurcation labels differing in float32: {int(lab.sum())} of {lab.size}")
    bl = np.array(a["basin_labels"]) != np.array(b["basin_labels"])
    print(f"runner: bistable basins {a['basins_n']}² brute {a['basins_s']:.1f} s (float64), "
          f"{b['basins_s']:.1f} s (float32); labels differing in float32 {100 * bl.mean():.2f} %")
    print(f"runner: basin_fractions of {a['fractions_n']} Duffing states {a['fractions_s']:.1f} s "
          f"(float64), {b['fractions_s']:.1f} s (float32); fractions "
          f"{[round(f, 4) for f in a['fractions']]} vs {[round(f, 4) for f in b['fractions']]}; "
          f"{a['integrator']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
