"""Bifurcation benchmark (run by hand).

    python benchmarks/bifurcation.py            # 400 values x 16 ICs x (300 + 64) meshes, r = 1
    python benchmarks/bifurcation.py --quick    # 40 values
    python benchmarks/bifurcation.py --warm-cache   # use the persistent compilation cache as is
    python benchmarks/bifurcation.py --gpu      # on the GPU where one is present (float64, float32)

The issue's configuration: preset `perfect_p2` (r = 1), 400 values of Ω, 16 initial
conditions, 300 transient + 64 kept meshes, default accuracy, labels by `gj.classify` (λ_max
where no period is found, shooting for QP verdicts), over two ranges: Ω ∈ [1.5, 2.5] and
the wide Ω ∈ [0.5, 2.5]. `gj.bifurcation` puts many values into one engine call and runs
each value with its own substeps (values grouped by substep count).

Baseline in the same run: the previous path — one value at a time, every value with the
substeps of the range's smallest Ω (`gj.classify` per value). Labels must be identical.

Compilation: by default the benchmark points gearjax's persistent compilation cache at a
fresh temporary directory, so "including compilation" means a first run on a new machine;
``--warm-cache`` leaves the cache alone (a second run) and says so.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np


def _worker(args):
    """One measurement in this (fresh) process: the path, the range; prints a JSON line."""
    import json

    import jax

    if not args.gpu:
        jax.config.update("jax_platform_name", "cpu")
    import gearjax as gj

    m = gj.presets.perfect_p2().nondim()
    vals = np.linspace(args.lo, args.hi, args.values)
    subs = sorted({gj.auto_substeps(m.replace(Omega=float(v))) for v in vals})
    ics = gj._analyses.bifurcation._ics(args.ics, m)

    def run():
        if args.path == "new":
            return gj.bifurcation(m, "Omega", vals, ics=ics, n_transient=300,
                                  n_keep=64)["label"].values
        solver = gj.Solver(substeps=max(subs))  # the previous path: one value at a time
        return np.stack([np.asarray(gj.classify(m.replace(Omega=float(v)), ics, 300, 64,
                                                solver=solver).label).astype(str) for v in vals])

    t = time.perf_counter()
    labels = run()
    cold = time.perf_counter() - t
    t = time.perf_counter()
    run()
    warm = time.perf_counter() - t
    np.save(args.labels, labels.astype(str))
    print(json.dumps({"cold": cold, "warm": warm, "subs": subs,
                      "platform": jax.devices()[0].platform, "devices": len(jax.devices())}))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--values", type=int, default=400)
    ap.add_argument("--ics", type=int, default=16)
    ap.add_argument("--warm-cache", action="store_true")
    ap.add_argument("--gpu", action="store_true")
    ap.add_argument("--worker", choices=["new", "old"])
    ap.add_argument("--lo", type=float)
    ap.add_argument("--hi", type=float)
    ap.add_argument("--labels")
    args = ap.parse_args()
    if args.quick:
        args.values = 40
    if args.worker:
        args.path = args.worker
        return _worker(args)
    import json
    import subprocess

    mode = "warm (as found)" if args.warm_cache else "cold (a fresh directory per process)"
    print(f"each measurement in a fresh process; persistent compilation cache: {mode}")
    rows = []
    tmp = tempfile.mkdtemp(prefix="gearjax-bench-")
    for lo, hi, target in [(1.5, 2.5, 20.0), (0.5, 2.5, 30.0)]:
        res = {}
        for path in ("new", "old"):
            env = dict(os.environ)
            if not args.warm_cache:
                env["GEARJAX_CACHE_DIR"] = tempfile.mkdtemp(dir=tmp)
            lab = os.path.join(tmp, f"{path}_{lo}.npy")
            cmd = [sys.executable, __file__, "--worker", path, "--lo", str(lo), "--hi", str(hi),
                   "--values", str(args.values), "--ics", str(args.ics), "--labels", lab]
            if args.gpu:
                cmd.append("--gpu")
            out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
            res[path] = json.loads(out.strip().splitlines()[-1])
            res[path]["labels"] = np.load(lab)
            print(f"[{lo}, {hi}] {path}: {res[path]['cold']:.1f} s first call, "
                  f"{res[path]['warm']:.1f} s second call ({res[path]['platform']}, substep groups "
                  f"{res[path]['subs']})",
                  flush=True)
        rows.append((lo, hi, target, res))
    n = args.values * args.ics * 364
    print(f"\n{args.values} values x {args.ics} ICs x (300 + 64) meshes = {n:.3g} "
          "trajectory-meshes per range")
    print("first call = including compilation (and tracing); second call = the same work again in "
          "the same process")
    print(f"{'range':12s} {'first call':>11s} {'target':>7s} {'baseline':>9s} {'ratio':>6s} | "
          f"{'2nd call':>9s} {'baseline':>9s} {'ratio':>6s} | labels vs baseline")
    for lo, hi, target, res in rows:
        new, old = res["new"], res["old"]
        diff = int(np.sum(new["labels"] != old["labels"]))
        same = "identical" if diff == 0 else f"{diff} of {new['labels'].size} differ"
        print(f"[{lo}, {hi}]  {new['cold']:9.1f} s {target:5.0f} s {old['cold']:7.1f} s "
              f"{old['cold'] / new['cold']:5.2f}x | {new['warm']:7.1f} s {old['warm']:7.1f} s "
              f"{old['warm'] / new['warm']:5.2f}x | {same}")
        counts = dict(zip(*np.unique(new["labels"], return_counts=True)))
        print(f"             labels {({str(k): int(v) for k, v in counts.items()})}")


if __name__ == "__main__":
    sys.exit(main())
