"""Basins benchmark (run by hand; each measurement in a fresh process, compilation included).

    python benchmarks/basins.py            # the issue's three cases
    python benchmarks/basins.py --quick    # smaller grids
    python benchmarks/basins.py --cold 3 --old DIR   # the cold start alone, with its breakdown

Cases:
- gear: preset `bistable` (coexisting P-1 and P-2, r = 1), x̄ ∈ [−2, 4], x̄' ∈ [−2, 2],
  200 × 200: brute force and cell mapping, their agreement, and the agreement of brute force
  with `gj.classify` (300 + 64 meshes, no early stopping) on a random sample of grid points;
- n2: `neighboring_p2` at Ω = 1.7 (N-1 and N-2, r = 21), 512 × 512, macro section;
- duffing: x'' + 0.15 x' − x + x³ = 0.2 cos t on [−2.2, 2.2]², 200 × 200, fixed step
  (64 Dopri8 steps per period).
Baseline in the same run: `gj.classify` on every grid point (the path before gj.basins),
timed on a sample of grid points after its compilation and extrapolated, plus that
compilation.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import numpy as np
from _cold import Timeline, cpu_seconds, print_breakdown


def _system(case):
    import jax.numpy as jnp

    import gearjax as gj

    if case == "duffing_auto":  # written the natural way: no steps_per_period
        def duff(t, y, a):
            return jnp.stack([y[1], -0.15 * y[1] + y[0] - y[0] ** 3 + 0.2 * jnp.cos(t)])

        return gj.ForcedSystem(duff, 2 * np.pi, None, name="duffing"), (-2.2, 2.2), (-2.2, 2.2)
    if case == "duffing5":  # five attractors: x'' + 0.08 x' + x³ = 0.2 cos t
        def duff5(t, y, a):
            return jnp.stack([y[1], -0.08 * y[1] - y[0] ** 3 + 0.2 * jnp.cos(t)])

        return gj.ForcedSystem(duff5, 2 * np.pi, None, name="duffing5"), (-3.0, 3.0), (-3.0, 3.0)
    if case == "gear":
        return gj.presets.bistable().nondim(), (-2.0, 4.0), (-2.0, 2.0)
    if case == "n2":
        return gj.presets.neighboring_p2().replace(omega_m=1.7e4).nondim(), (-2.0, 4.0), (-2.0, 2.0)

    def duff(t, y, a):
        return jnp.stack([y[1], -0.15 * y[1] + y[0] - y[0] ** 3 + 0.2 * jnp.cos(t)])

    return gj.ForcedSystem(duff, 2 * np.pi, None, steps_per_period=64, name="duffing"), \
        (-2.2, 2.2), (-2.2, 2.2)


def _one(case, method, n, out):
    """One case in this (fresh) process: the first call (cold: the benchmark runs it with
    an empty compilation cache) and a second one (warm), with the cold call's breakdown
    (`_cold.Timeline`: import, trace, lowering and compilation of each program, the rest)."""
    import threading

    t_imp = time.perf_counter()
    import gearjax as gj

    t_imp = time.perf_counter() - t_imp
    timeline = Timeline().start()
    sysm, xr, vr = _system(case)
    if case == "duffing5":  # basin_fractions of n random states
        rng = np.random.default_rng(0)
        ics = np.stack([rng.uniform(*xr, n), rng.uniform(*vr, n)], 1)
        t = time.perf_counter()
        ds = gj.basin_fractions(sysm, ics)
        wall = time.perf_counter() - t
        print(json.dumps({"wall": wall, "labels": ds["label"].values.tolist(),
                          "fractions": ds["fraction"].values.tolist(),
                          "integrator": ds.attrs.get("integrator", ""),
                          "unresolved": ds.attrs["unresolved_fraction"],
                          "steps": float(ds["steps"].values.mean())}))
        return
    t, c, t0 = time.perf_counter(), cpu_seconds(), time.time()
    ds = gj.basins(sysm, x=(*xr, n), v=(*vr, n), method=method)
    wall, cpu = time.perf_counter() - t, cpu_seconds() - c
    breakdown = {**timeline.report(t0, time.time(), threading.get_ident()), "import": t_imp,
                 "wall": wall, "cpu": cpu}
    warm = warm_cpu = None
    if case in ("gear", "duffing_auto"):
        t, c = time.perf_counter(), cpu_seconds()
        gj.basins(sysm, x=(*xr, n), v=(*vr, n), method=method)
        warm, warm_cpu = time.perf_counter() - t, cpu_seconds() - c
    gj.save(ds, out)
    print(json.dumps({"wall": wall, "warm": warm, "warm_cpu": warm_cpu,
                      "labels": ds["label"].values.tolist(),
                      "integrator": ds.attrs.get("integrator", ""),
                      "fractions": ds["fraction"].values.tolist(),
                      "steps": float(ds["steps"].values.mean()),
                      "boundary": ds.attrs.get("boundary_fraction"),
                      "unresolved": ds.attrs["unresolved_fraction"],
                      "shared": ds.attrs["shared_cells"], "breakdown": breakdown}))


def _baseline(case, n, sample, out):
    import jax.numpy as jnp

    import gearjax as gj

    sysm, xr, vr = _system(case)
    xs, vs = np.linspace(*xr, n), np.linspace(*vr, n)
    rng = np.random.default_rng(0)
    ij = np.stack([rng.integers(0, n, sample), rng.integers(0, n, sample)], 1)
    ys = jnp.asarray(np.stack([xs[ij[:, 1]], vs[ij[:, 0]]], 1))
    t = time.perf_counter()
    gj.classify(sysm, ys)  # compile at this batch size (λ where needed, as by default)
    t_first = time.perf_counter() - t
    t = time.perf_counter()
    mo = gj.classify(sysm, ys)
    t_run = time.perf_counter() - t
    t_compile = max(t_first - t_run, 0.0)
    np.savez(out, ij=ij, label=np.asarray(mo.label, dtype=str),
             pts=np.asarray(mo.macro_points())[:, -2:])
    print(json.dumps({"compile": t_compile, "extrapolated": t_compile + t_run * n * n / sample}))


def _run(args, old=None):
    """A fresh process with an empty compilation cache (a new directory: every figure is
    cold, the cache's writes included); ``old``: a checkout whose gearjax runs instead (the
    baseline runner)."""
    import os
    import shutil
    import tempfile

    cache = tempfile.mkdtemp(prefix="gjcache_")
    env = dict(os.environ, GEARJAX_CACHE_DIR=cache)
    env.pop("GEARJAX_COMPILATION_CACHE", None)
    if old:
        env["PYTHONPATH"] = old
    try:
        p = subprocess.run([sys.executable, __file__] + args, capture_output=True, text=True,
                           env=env)
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    if p.returncode:
        print(p.stderr[-3000:])
        raise SystemExit(p.returncode)
    return json.loads(p.stdout.strip().splitlines()[-1])


def _agreement(a, b):
    """Fraction of grid points where two basin maps name the same attractor (attractors
    matched by label and section points)."""
    amap = {}
    for i in range(a.sizes["attractor"]):
        pa = np.stack([a["points_x"].values[i], a["points_v"].values[i]], 1)
        pa = pa[np.isfinite(pa[:, 0])]
        best, dbest = -9, np.inf
        for j in range(b.sizes["attractor"]):
            if b["label"].values[j] != a["label"].values[i]:
                continue
            pb = np.stack([b["points_x"].values[j], b["points_v"].values[j]], 1)
            pb = pb[np.isfinite(pb[:, 0])]
            d = np.min(np.linalg.norm(pa[:, None] - pb[None], axis=-1))
            if d < dbest:
                best, dbest = j, d
        amap[i] = best
    ma = np.vectorize(lambda k: amap.get(int(k), -9) if k >= 0 else k)(a["basin"].values)
    return float(np.mean(ma == b["basin"].values))


def _peer(n, transient, out):
    """pynamicalsys 1.7 on the Duffing grid: RK4 at the gearjax fixed step (64 per period),
    DBSCAN on the stroboscopic map after ``transient`` periods (64 more sampled). Prints
    {wall, labels (n, n)} as JSON; the labels are saved to ``out``."""
    from pynamicalsys import ContinuousDynamicalSystem

    _, xr, vr = _system("duffing")
    X, V = np.meshgrid(np.linspace(*xr, n), np.linspace(*vr, n))
    u = np.stack([X.ravel(), V.ravel()], 1)
    ds = ContinuousDynamicalSystem(model="duffing")  # x'' + δx' − αx + βx³ = γ cos ωt
    ds.integrator("rk4", time_step=2 * np.pi / 64)
    t = time.perf_counter()
    lab = ds.basin_of_attraction(u, 64, parameters=[0.15, 1.0, 1.0, 0.2, 1.0],
                                 transient_time=transient * 2 * np.pi, map_type="SM",
                                 sampling_time=2 * np.pi, eps=0.05)
    wall = time.perf_counter() - t
    np.save(out, np.asarray(lab).reshape(n, n))
    print(json.dumps({"wall": wall}))


def _peer_agreement(basin, peer):
    """Fraction of grid points where the peer's cluster is the gearjax attractor it mostly
    overlaps (DBSCAN's noise, −1, never agrees), and the number of peer clusters."""
    out = np.zeros(basin.shape, bool)
    clusters = [c for c in np.unique(peer) if c >= 0]
    for c in clusters:
        sel = peer == c
        vals, counts = np.unique(basin[sel], return_counts=True)
        out |= sel & (basin == vals[np.argmax(counts)])
    return float(out.mean()), len(clusters)


def _efficiency(n):
    """The runner's rate (trajectory-meshes integrated per second of the brute-force run,
    warm) over the engine's batch rate on the same states (warm), bistable case."""
    import gearjax as gj

    m, xr, vr = _system("gear")
    gj.basins(m, x=(*xr, n), v=(*vr, n))  # compile
    t = time.perf_counter()
    ds = gj.basins(m, x=(*xr, n), v=(*vr, n))
    wall = time.perf_counter() - t
    work = float(ds["steps"].values.sum()) * int(ds.attrs["r"])
    X, V = np.meshgrid(np.linspace(*xr, n), np.linspace(*vr, n))
    y = np.stack([X.ravel(), V.ravel()], 1)[:4096]
    k = 50
    gj.iterate(m, y, k, last_only=True)
    t = time.perf_counter()
    gj.iterate(m, y, k, last_only=True)
    rate = len(y) * k / (time.perf_counter() - t)
    return work / wall, rate, wall


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--one", nargs=4, metavar=("CASE", "METHOD", "N", "OUT"))
    ap.add_argument("--baseline", nargs=4, metavar=("CASE", "N", "SAMPLE", "OUT"))
    ap.add_argument("--cases", default="gear,n2,duffing,duffing_auto,duffing5")
    ap.add_argument("--old", metavar="DIR", help="a checkout of the baseline (e.g. `git worktree "
                    "add /tmp/old 690828d`, the per-mesh runner): its times and labels beside")
    ap.add_argument("--old-fractions", action="store_true",
                    help="run the baseline on the 10^5-state fractions too (about 3 minutes)")
    ap.add_argument("--peer", type=int, default=50, metavar="N",
                    help="pynamicalsys on an N x N Duffing grid beside gearjax's (0: skip; "
                    "about 15 s for 50, 240 s for 200)")
    ap.add_argument("--peer-transient", type=int, default=200)
    ap.add_argument("--peer-one", nargs=3, metavar=("N", "TRANSIENT", "OUT"),
                    help=argparse.SUPPRESS)
    ap.add_argument("--cold", type=int, default=0, metavar="K",
                    help="only the cold start: the bistable 200² brute force in K fresh processes "
                    "with empty caches (and the --old checkout's, alternating), each with its "
                    "breakdown (import, trace, lowering, compilation per program, the rest)")
    args = ap.parse_args()
    if args.peer_one:
        return _peer(int(args.peer_one[0]), int(args.peer_one[1]), args.peer_one[2])
    if args.one:
        return _one(args.one[0], args.one[1], int(args.one[2]), args.one[3])
    if args.baseline:
        return _baseline(args.baseline[0], int(args.baseline[1]), int(args.baseline[2]),
                         args.baseline[3])
    if args.cold:
        return _cold_start(args.cold, args.old, 100 if args.quick else 200)
    import tempfile

    import jax

    import gearjax as gj

    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; float64; each figure in a fresh "
          "process with an empty compilation cache (cold), warm = a second call there")
    sizes = {"gear": 200, "n2": 512, "duffing": 200, "duffing_auto": 200, "duffing5": 100_000}
    if args.quick:
        sizes = {"gear": 100, "n2": 128, "duffing": 100, "duffing_auto": 100, "duffing5": 10_000}
    # issue 24's targets (2-core CPU)
    targets = {("gear", "brute"): (6, 2.5), ("gear", "cell"): (4, 1.5), ("n2", "brute"): (30, None),
               ("n2", "cell"): (15, None), ("duffing", "brute"): (None, None),
               ("duffing_auto", "brute"): (10, None), ("duffing5", "fractions"): (30, None)}
    tmp = tempfile.mkdtemp()
    for case in args.cases.split(","):
        n = sizes[case]
        methods = {"gear": ["brute", "cell"], "n2": ["brute", "cell"]}.get(case, ["brute"])
        if case == "duffing5":
            r = _run(["--one", case, "fractions", str(n), f"{tmp}/{case}.npz"])
            old = _run(["--one", case, "fractions", str(n), f"{tmp}/{case}_old.npz"], args.old) \
                if args.old and args.old_fractions else None
            print(f"\nduffing5 (x'' + 0.08x' + x³ = 0.2 cos t): basin_fractions of {n} random "
                  f"states in [-3, 3]²: {r['wall']:.1f} s cold (target <= 30 s)"
                  + (f", baseline runner {old['wall']:.1f} s ({old['wall'] / r['wall']:.1f}x)"
                     if old else ", baseline runner (issue 24, measured before the change) 176 s")
                  + f"; {r['integrator']}")
            print("  " + ", ".join(f"{lab} {100 * f:.2f} %"
                                   for lab, f in zip(r["labels"], r["fractions"]))
                  + f"; unresolved {100 * r['unresolved']:.2f} %, mean steps {r['steps']:.1f}")
            continue
        res = {m: _run(["--one", case, m, str(n), f"{tmp}/{case}_{m}.npz"]) for m in methods}
        olds = {}
        if args.old and case != "duffing_auto":
            olds = {m: _run(["--one", case, m, str(n), f"{tmp}/{case}_{m}_old.npz"], args.old)
                    for m in methods}
        base = _run(["--baseline", case, str(n), "1024" if case != "n2" else "512",
                     f"{tmp}/{case}_base.npz"]) if case != "duffing_auto" else None
        ds = gj.load(f"{tmp}/{case}_brute.npz")
        print(f"\n{case}: {n} x {n} grid; attractors (brute) "
              + ", ".join(f"{lab} {100 * f:.1f} %" for lab, f in zip(res["brute"]["labels"],
                                                                   res["brute"]["fractions"])))
        for m in methods:
            r = res[m]
            cold_t, warm_t = targets[(case, m)]
            extra = f", boundary cells redone {100 * r['boundary']:.1f} %" if m == "cell" else ""
            line = (f"  {m:5s} {r['wall']:6.1f} s cold"
                    + (f" (target <= {cold_t} s)" if cold_t else ""))
            if r.get("warm") is not None:
                line += f", {r['warm']:.2f} s warm" + (f" (target <= {warm_t} s)" if warm_t else "")
            if m in olds:
                o = olds[m]
                line += (f"; baseline runner {o['wall']:.1f} s cold ({o['wall'] / r['wall']:.1f}x)"
                         + (f", {o['warm']:.2f} s warm ({o['warm'] / r['warm']:.1f}x)"
                            if o.get("warm") and r.get("warm") else ""))
            print(line + f"; mean section steps {r['steps']:.1f}, unresolved "
                  f"{100 * r['unresolved']:.2f} %, shared cells {r['shared']}{extra}")
            if case == "gear" and r.get("breakdown"):
                print_breakdown(r["breakdown"], indent="        ")
            if m in olds:
                same = _agreement(gj.load(f"{tmp}/{case}_{m}_old.npz"),
                                  gj.load(f"{tmp}/{case}_{m}.npz"))
                print(f"        labels equal to the baseline runner's on {100 * same:.3f} % "
                      "of points")
        if r.get("integrator"):
            print(f"  integrator: {res['brute']['integrator']}")
        if case == "duffing_auto":
            fixed = _run(["--one", "duffing", "brute", str(n), f"{tmp}/duffing_fixed.npz"])
            fa, fb = sorted(res["brute"]["fractions"]), sorted(fixed["fractions"])
            largest = (max(abs(x - y) for x, y in zip(fa, fb)) if len(fa) == len(fb)
                       else float("nan"))
            print(f"  fractions {fa} against the fixed 64 steps' {fb}: largest difference "
                  f"{largest:.4f} (target <= 0.005); baseline (issue 24, adaptive solver): "
                  "88-121 s")
            continue
        z = np.load(f"{tmp}/{case}_base.npz")
        lab_b = ds["label"].values[ds["basin"].values]
        lab_b = np.where(ds["basin"].values < 0, "diverged/unresolved", lab_b)
        ij, ref = z["ij"], z["label"]
        settled = ~np.isin(ref, ["aperiodic", "QP", "diverged"])
        agree_cls = float(np.mean(lab_b[ij[:, 0], ij[:, 1]][settled] == ref[settled]))
        print(f"  gj.classify on every point (extrapolated from a sample, compile "
              f"{base['compile']:.1f} s) {base['extrapolated']:7.1f} s: "
              f"{base['extrapolated'] / res['brute']['wall']:.1f}x the brute force; on "
              f"{int(settled.sum())} sampled points with a period {100 * agree_cls:.2f} % same "
              "label")
        if "cell" in res:
            dc = gj.load(f"{tmp}/{case}_cell.npz")
            print(f"  brute vs cell mapping: {100 * _agreement(ds, dc):.2f} % of points agree")
        if case == "gear" and n == 200:
            saved = _saved_agreement(ds)
            print(f"  labels equal to those saved from the per-mesh runner (before issue 24): "
                  f"{100 * saved:.3f} % of points (target >= 99.9 %)")
    if "gear" in args.cases.split(","):
        achieved, rate, wall = _efficiency(sizes["gear"])
        print(f"\nrunner efficiency (bistable {sizes['gear']}², brute, warm {wall:.2f} s): "
              f"{achieved:.3g} trajectory-meshes/s integrated, engine batch rate on the same "
              f"states {rate:.3g}/s: {100 * achieved / rate:.0f} % (target >= 50 %)")
    if args.peer:
        _peer_comparison(args.peer, args.peer_transient, tmp)


def _cold_start(k, old, n):
    """The cold first call, K times: this checkout's and (``old``) the baseline's in turn,
    each in a fresh process with an empty compilation cache, with its breakdown; then the
    medians and the labels' agreement of the last two runs."""
    import os
    import tempfile

    import gearjax as gj

    tmp = tempfile.mkdtemp()
    print(f"bistable {n}² brute force, cold (a fresh process, an empty compilation cache; "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the start)")
    runs = {"this code": [], "baseline": []}
    for i in range(k):
        for who, path in (("this code", None), ("baseline", old)):
            if who == "baseline" and not old:
                continue
            r = _run(["--one", "gear", "brute", str(n), f"{tmp}/{who[0]}.npz"], path)
            runs[who].append(r)
            print(f"  {who} #{i + 1}: {r['wall']:.2f} s cold, {r['warm']:.2f} s warm "
                  f"({r['warm_cpu']:.2f} s CPU; load average {os.getloadavg()[0]:.1f})")
            print_breakdown(r["breakdown"])
    for who, rs in runs.items():
        if rs:
            print(f"{who}: median {np.median([r['wall'] for r in rs]):.2f} s cold "
                  f"({np.median([r['breakdown']['cpu'] for r in rs]):.2f} s CPU), "
                  f"{np.median([r['warm'] for r in rs]):.2f} s warm "
                  f"({np.median([r['warm_cpu'] for r in rs]):.2f} s CPU)")
    if old:
        print("labels equal on "
              f"{100 * _agreement(gj.load(f'{tmp}/b.npz'), gj.load(f'{tmp}/t.npz')):.3f} % of "
              "points")


def _saved_agreement(ds):
    """Label agreement with the per-mesh runner's labels saved in benchmarks/data."""
    import pathlib

    z = np.load(pathlib.Path(__file__).parent / "data" / "old_runner_bistable200.npz")
    new = np.where(ds["basin"].values >= 0,
                   ds["label"].values[np.clip(ds["basin"].values, 0, None)], "none")
    old = np.where(z["basin"] >= 0, z["label"][np.clip(z["basin"], 0, None)], "none")
    return float(np.mean(new == old))


def _peer_comparison(n, transient, tmp):
    import gearjax as gj

    try:
        import pynamicalsys  # noqa: F401
    except ImportError:
        print("\npeer: pynamicalsys not installed (pip install -e '.[bench]'); skipped")
        return
    ours = _run(["--one", "duffing", "brute", str(n), f"{tmp}/peer_ours.npz"])
    peer = _run(["--peer-one", str(n), str(transient), f"{tmp}/peer.npy"])
    basin = gj.load(f"{tmp}/peer_ours.npz")["basin"].values
    agree, n_clusters = _peer_agreement(basin, np.load(f"{tmp}/peer.npy"))
    print(f"\npeer, Duffing {n} x {n} (64 fixed steps per period both: RK4 there, Dopri8 here): "
          f"pynamicalsys 1.7 (DBSCAN on the stroboscopic map after {transient} periods) "
          f"{peer['wall']:.1f} s, {n_clusters} clusters; gearjax brute {ours['wall']:.1f} s (ratio "
          f"{peer['wall'] / ours['wall']:.1f}x); labels agree on {100 * agree:.2f} % of points")


if __name__ == "__main__":
    main()
