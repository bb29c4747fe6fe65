"""Shock benchmark (run by hand; in a fresh process with an empty compilation cache).

    python benchmarks/shocks.py            # bistable P-1 and neighboring_p2 N-1, 64 directions
    python benchmarks/shocks.py --quick    # 16 directions

Cases: the smooth attractor of `bistable` (P-1, r = 1: one phase) and of `neighboring_p2` at
Ω = 1.7 (N-1, r = 21: 21 phases), over all Σ_μ phases × 64 directions of the state plane,
max_shock 4 b, 32 scan steps, tolerance 1e-4.
Baseline in the same run: the same scan and bisection written with `gj.basin_fractions`
(one call per scan line and bisection step and phase, the attractor told by its Σ_M point),
timed on a sample of lines (phase, direction) and extrapolated, plus its first call.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from _cold import answer, cold_child


def _case(name):
    import gearjax as gj

    m = gj.presets.bistable().nondim() if name == "bistable" else \
        gj.presets.neighboring_p2().nondim().replace(Omega=1.7)
    rng = np.random.default_rng(0)
    ics = np.stack([rng.uniform(-2, 4, 256), rng.uniform(-2, 2, 256)], 1)
    bf = gj.basin_fractions(m, ics)
    a = [i for i, lab in enumerate(bf["label"].values) if lab in ("P-1", "N-1")][0]
    return gj, m, bf, a


def _tool(name, n_dir):
    gj, m, bf, a = _case(name)
    t = time.perf_counter()
    ds = gj.shock_robustness(m, bf, a, directions="all", n_directions=n_dir, max_shock=4.0)
    dt = time.perf_counter() - t
    return {"time": dt, "mfs": ds.attrs["mfs"], "phases": int(ds.sizes["phase"]),
            "label": ds.attrs["label"], "dest": ds.attrs["mfs_destination_label"],
            "shock": np.nan_to_num(ds["shock"].values, nan=-1).tolist()}


def _baseline(name, n_dir, sample):
    gj, m, bf, a = _case(name)
    pts = np.atleast_2d(np.asarray(json.loads(bf.attrs["catalogue"])[a]["macro"], float))
    p = int(bf["micro_period"].values[a])
    orbit = np.asarray(gj.iterate(m, pts[0], p).y) if p > 1 else pts[:1]
    orbit = np.concatenate([pts[:1], orbit[:-1]]) if p > 1 else orbit

    def fate_ok(states, k):  # a user's loop: carry to phase 0, then basin_fractions
        ys = np.asarray(gj.iterate(m, states, p - k, start=k, last_only=True).y) if p - k else states
        out = gj.basin_fractions(m, ys)
        # the attractor is ours when its Σ_M point is ours, within the catalogue's tolerance
        good = [np.min(np.linalg.norm(pts - np.atleast_2d(np.asarray(e["macro"]))[0], axis=1)) < 0.05
                for e in json.loads(out.attrs["catalogue"])]
        return np.array([f >= 0 and good[f] for f in out["fate"].values])

    th = 2 * np.pi * np.arange(n_dir) / n_dir
    s = 4.0 * np.arange(1, 33) / 32
    t0 = time.perf_counter()
    fate_ok(orbit[:1] + 0.1, 0)
    first = time.perf_counter() - t0
    rng = np.random.default_rng(1)
    lines = [(int(rng.integers(p)), int(rng.integers(n_dir))) for _ in range(sample)]
    t0 = time.perf_counter()
    for k, j in lines:  # one line: its scan, then the bisection of its first bracket
        e = np.array([np.cos(th[j]), np.sin(th[j])])
        ok = fate_ok(orbit[k] + s[:, None] * e, k)
        if ok.all():
            continue
        i = int(np.argmin(ok))
        lo, hi = (s[i - 1] if i else 0.0), s[i]
        while hi - lo > 1e-4:
            mid = 0.5 * (lo + hi)
            if fate_ok((orbit[k] + mid * e)[None], k)[0]:
                lo = mid
            else:
                hi = mid
    per = (time.perf_counter() - t0) / sample
    return {"first": first, "per_line": per, "estimate": first + per * n_dir * p}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--child", nargs=2)
    a = ap.parse_args()
    if a.child:
        return answer(a.child, {"tool": _tool, "baseline": _baseline})
    n_dir, sample = (16, 2) if a.quick else (64, 3)
    for name in ("bistable", "neighboring_p2"):
        got = cold_child(__file__, "tool", name, n_dir)
        base = cold_child(__file__, "baseline", name, n_dir, sample)
        print(f"{name}: {got['label']}, {got['phases']} phase(s) x {n_dir} directions:")
        print(f"  gj.shock_robustness     {got['time']:8.1f} s  (cold, compilation included); "
              f"MFS {got['mfs']:.4f} b -> {got['dest']}")
        print(f"  basin_fractions loop    {base['estimate']:8.1f} s  (first call {base['first']:.1f} s, "
              f"then {base['per_line']:.1f} s a line (phase, direction) over {sample} sampled)")
        print(f"  ratio baseline / tool   {base['estimate'] / got['time']:8.2f}")


if __name__ == "__main__":
    main()
