"""Operating-map benchmark (run by hand; each measurement in a fresh process with an empty
compilation cache, so compilation is included).

    python benchmarks/operating_map.py              # 40 x 40 map, 256 states per point
    python benchmarks/operating_map.py --quick      # 10 x 10, 64 states
    python benchmarks/operating_map.py --dask       # also 1 vs 2 Dask workers on 8 rows

The map: preset `neighboring_p2` (r = 21: N-1 and N-2 coexist), Ω ∈ [1.2, 2.4] ×
F̄_m ∈ [0.2, 2.0], random states in x̄ ∈ [−2, 4], x̄' ∈ [−2, 2].
Baseline in the same run: `gj.basin_fractions` point by point on the same states (what a
user would write without `gj.operating_map`), timed on a sample of points after its
compilation and extrapolated to the whole map, plus that compilation.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _cold import answer, cold_child


def _setup(n, n_ics):
    import gearjax as gj

    m = gj.presets.neighboring_p2().nondim()
    rng = np.random.default_rng(0)
    ics = np.stack([rng.uniform(-2, 4, n_ics), rng.uniform(-2, 2, n_ics)], 1)
    params = {"Omega": np.linspace(1.2, 2.4, n), "Fm": np.linspace(0.2, 2.0, n)}
    return gj, m, ics, params


def _map(n, n_ics, rows=None, workers=0):
    gj, m, ics, params = _setup(n, n_ics)
    if rows is not None:
        params["Fm"] = params["Fm"][:rows]
    client = None
    if workers:
        from distributed import Client, LocalCluster

        lc = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                          dashboard_address=None, silence_logs=40)
        client = Client(lc)
    t = time.perf_counter()
    ds = gj.operating_map(m, params, ics=ics, client=client)
    dt = time.perf_counter() - t
    if client is not None:
        client.close()
        lc.close()
    return {"time": dt, "points": int(ds["n_attractors"].size),
            "trajectories": int(ds["fate"].size),
            "fate_sha": __import__("hashlib").sha256(ds["fate"].values.tobytes()).hexdigest(),
            "safe": float(ds["safe"].values.mean()),
            "multistable": float((ds["n_attractors"].values > 1).mean()),
            "attractors": int(ds.sizes["attractor"]),
            "labels": sorted(set(ds["label"].values.ravel()) - {""})}


def _baseline(n, n_ics, sample):
    gj, m, ics, params = _setup(n, n_ics)
    rng = np.random.default_rng(1)
    pts = [(float(rng.choice(params["Omega"])), float(rng.choice(params["Fm"])))
           for _ in range(sample + 1)]
    t = time.perf_counter()
    gj.basin_fractions(m.replace(Omega=pts[0][0], Fm=pts[0][1]), ics)
    first = time.perf_counter() - t
    t = time.perf_counter()
    for om, F in pts[1:]:
        gj.basin_fractions(m.replace(Omega=om, Fm=F), ics)
    per = (time.perf_counter() - t) / sample
    return {"first": first, "per_point": per, "estimate": first + per * (n * n - 1)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--dask", action="store_true")
    ap.add_argument("--child", nargs=2)
    a = ap.parse_args()
    if a.child:
        return answer(a.child, {"map": _map, "baseline": _baseline})
    n, n_ics, sample = (10, 64, 10) if a.quick else (40, 256, 40)
    got = cold_child(__file__, "map", n, n_ics)
    base = cold_child(__file__, "baseline", n, n_ics, sample)
    print(f"operating map {n} x {n}, {n_ics} states per point ({got['trajectories']} "
          "trajectories), neighboring_p2 (r = 21):")
    print(f"  gj.operating_map        {got['time']:8.1f} s  (cold, compilation included; "
          f"target <= 600 s for 40 x 40 x 256)")
    print(f"  point-by-point baseline {base['estimate']:8.1f} s  "
          f"(first point {base['first']:.1f} s, then {base['per_point']:.3f} s a point over "
          f"{sample} sampled points)")
    print(f"  ratio baseline / map    {base['estimate'] / got['time']:8.2f}")
    print(f"  {got['attractors']} attractor identities, labels {got['labels']}; multistable at "
          f"{100 * got['multistable']:.0f} % of the points, safe at {100 * got['safe']:.0f} %")
    if a.dask:
        rows = 8
        local = cold_child(__file__, "map", n, n_ics, rows)
        one = cold_child(__file__, "map", n, n_ics, rows, 1)
        two = cold_child(__file__, "map", n, n_ics, rows, 2)
        print(f"Dask LocalCluster, {rows} rows of {n} points (compilation on every worker):")
        print(f"  local {local['time']:.1f} s, 1 worker {one['time']:.1f} s, 2 workers "
              f"{two['time']:.1f} s: 1 -> 2 workers x{one['time'] / two['time']:.2f}")
        same = local["fate_sha"] == one["fate_sha"] == two["fate_sha"]
        print(f"  fates bit for bit equal to the local run: {same}")


if __name__ == "__main__":
    main()
