"""GPU benchmark (run by hand, where a GPU is present): the engine and a bifurcation
diagram in float64 and in float32, and what float32 costs in accuracy.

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
    return {"platform": jax.devices()[0].platform, "device": str(jax.devices()[0]),
            "dtype": str(dtype), "rate": B * N / float(np.median(ts)), "compile": compile_s,
            "one": one.tolist(), "ten": ten.tolist(), "bifurcation_s": t_bif,
            "labels": ds["label"].values.astype(str).tolist()}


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
        print(f"no GPU present (jax {jax.__version__} sees {sorted(platforms)}): nothing to measure here; "
              "run this on a machine with a GPU and jax[cuda12] installed")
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
