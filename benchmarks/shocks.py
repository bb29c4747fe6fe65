"""Shock benchmark (run by hand; each code in a fresh process with an empty compilation cache).

    python benchmarks/shocks.py            # the Duffing lines and bistable's P-1 (64 directions)
    python benchmarks/shocks.py --quick    # bistable over 16 directions, no old fine scan there

Cases (issue 34):
- the bistable Duffing x'' + 0.15 x' − x + x³ = 0.2 cos t (period 2π, a `gj.ForcedSystem`
  written the natural way: no steps_per_period), its attractors from `gj.basin_fractions`
  of 256 random states in [−2, 2]²; the lines from the left attractor along +x̄' and from
  the right one along −x̄';
- `bistable`'s P-1 (r = 1: one phase) over 64 directions of the state plane.
Each is run by today's `gj.shock_robustness` (default: resolution 1e-3; fine: 1e-4 for the
Duffing, 2.5e-4 for bistable) and by the code before issue 34 in the same run
(`benchmarks/_shocks_baseline.py`; default: 32 scan points up to max_shock 4; fine: 3000),
tolerance 1e-4, max_shock 4. The first call of each process is cold (compilation
included); "warm" is the same call again (the old code's fine scan runs after its default,
so it is as warm as its shapes allow). The scan's rate beside `gj.basin_fractions` on the
same number of states (the default scan's count): the runner's rate.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _cold import answer, cold_child


def _duffing():
    import jax.numpy as jnp

    import gearjax as gj

    def duff(t, y, a):
        return jnp.stack([y[1], -0.15 * y[1] + y[0] - y[0] ** 3 + 0.2 * jnp.cos(t)])

    m = gj.ForcedSystem(duff, 2 * np.pi, None, name="duffing")
    rng = np.random.default_rng(0)
    bf = gj.basin_fractions(m, np.stack([rng.uniform(-2, 2, 256), rng.uniform(-2, 2, 256)], 1))
    x = bf["points_x"].values[:, 0]
    left, right = int(np.argmin(x)), int(np.argmax(x))
    return m, bf, [("left, +v", left, np.array([[0.0, 1.0]])),
                   ("right, -v", right, np.array([[0.0, -1.0]]))]


def _bistable(n_dir):
    import gearjax as gj

    m = gj.presets.bistable().nondim()
    rng = np.random.default_rng(0)
    bf = gj.basin_fractions(m, np.stack([rng.uniform(-2, 4, 256), rng.uniform(-2, 2, 256)], 1))
    a = list(bf["label"].values).index("P-1")
    th = 2 * np.pi * np.arange(n_dir) / n_dir
    return m, bf, [(f"P-1, {n_dir} directions", a, np.stack([np.cos(th), np.sin(th)], 1))]


def _case(name, n_dir):
    return _duffing() if name == "duffing" else _bistable(n_dir)


def _timed(fn):
    t = time.perf_counter()
    ds = fn()
    return ds, time.perf_counter() - t


def _summary(ds, dt):
    s = ds["shock"].values
    return {"time": dt, "mfs": float(np.nanmin(s)) if np.isfinite(s).any() else float("nan"),
            "states": int(ds.attrs.get("shocked_states", -1)),
            "dest": ds.attrs["mfs_destination_label"],
            "shock": np.nan_to_num(s, nan=-1).ravel().tolist()}


def _new(name, n_dir, fine):
    """Today's tool: each line cold, warm and fine, and basin_fractions on as many states."""
    import gearjax as gj

    m, bf, lines = _case(name, n_dir)
    out = []
    for label, a, e in lines:
        def run(**kw):
            return gj.shock_robustness(m, bf, a, directions=e, tol=1e-4, **kw)

        cold = _summary(*_timed(run))
        ds, dt = _timed(run)
        warm = _summary(ds, dt)
        fine_ = _summary(*_timed(lambda: run(resolution=fine)))
        # the runner's rate: basin_fractions on the default scan's number of states (the
        # shocked states along the lines), a second call (warm)
        s = 1e-3 * np.arange(1, warm["states"] // len(e) + 1)  # the scan's points, evenly
        ics = (ds["state"].values[0][None, None] + s[None, :, None] * e[:, None]).reshape(-1, 2)
        gj.basin_fractions(m, ics)
        _, bft = _timed(lambda: gj.basin_fractions(m, ics))
        out.append({"line": label, "cold": cold, "warm": warm, "fine": fine_,
                    "bf_states": len(ics), "bf_time": bft, "integrator": ds.attrs["integrator"]})
    return out


def _old(name, n_dir, fine_n, fine_sample):
    """The code before issue 34: default (cold) and fine (n_scan = fine_n) on ``fine_sample``
    of the directions (all: None)."""
    import _shocks_baseline as old

    m, bf, lines = _case(name, n_dir)
    out = []
    for label, a, e in lines:
        def run(ee=e, **kw):
            return old.shock_robustness(m, bf, a, directions=ee, tol=1e-4, **kw)

        cold = _summary(*_timed(run))
        ee = e if fine_sample is None else e[np.asarray(fine_sample)]
        fine_ = _summary(*_timed(lambda: run(ee, n_scan=fine_n))) if fine_n else None
        out.append({"line": label, "cold": cold, "fine": fine_, "fine_directions": len(ee)})
    return out


def _print(name, new, old, fine, fine_sample):
    for i, (nw, od) in enumerate(zip(new, old)):
        # the first line of a process is cold; a later one finds its programs compiled
        first = "cold" if i == 0 else "1st call"
        print(f"\n{name} {nw['line']} ({nw['integrator'] or 'its own solver'}):")
        c, w = nw["cold"], nw["warm"]
        print(f"  new default (1e-3) MFS {c['mfs']:.4f} -> {c['dest']:<9} {c['time']:7.1f} s "
              f"{first}, {w['time']:.1f} s warm, {w['states']} shocked states")
        c = od["cold"]
        print(f"  old default (32)   MFS {c['mfs']:.4f} -> {c['dest']:<9} {c['time']:7.1f} s "
              f"{first}")
        f = nw["fine"]
        print(f"  new fine ({fine:g})  MFS {f['mfs']:.4f}              {f['time']:7.1f} s warm, "
              f"{f['states']} shocked states")
        if od["fine"] is not None:
            f = od["fine"]
            part = ("" if fine_sample is None
                    else f" ({od['fine_directions']} of the directions: {fine_sample})")
            print(f"  old fine (3000)    MFS {f['mfs']:.4f}              {f['time']:7.1f} s{part}")
            if fine_sample is not None:
                s = np.asarray(nw["warm"]["shock"])[np.asarray(fine_sample)]
                print(f"    new default on those directions: {np.round(s, 4).tolist()}; "
                      f"old fine: {np.round(f['shock'], 4).tolist()}")
        print(f"  basin_fractions of {nw['bf_states']} states on the lines (warm): "
              f"{nw['bf_time']:.1f} s, the new scan of as many {nw['warm']['time']:.1f} s")
        print(f"  ratio old / new, default, {first}: {od['cold']['time'] / nw['cold']['time']:.1f}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--child", nargs=2)
    a = ap.parse_args()
    if a.child:
        return answer(a.child, {"new": _new, "old": _old})
    import jax

    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; float64; each code in a fresh "
          "process with an empty compilation cache (its first call cold)")
    n_dir = 16 if a.quick else 64
    # the old fine scan of 64 directions (192,000 states) on a sample of 8 directions,
    # the MFS's (index 60 of 64: -22.5 deg) among them
    sample = None if a.quick else [0, 8, 16, 24, 32, 40, 48, 60]
    for name, fine, n, fs, fn in (("duffing", 1e-4, 2, None, 3000),
                                  ("bistable", 2.5e-4, n_dir, sample, 0 if a.quick else 3000)):
        new = cold_child(__file__, "new", name, n, fine)
        old = cold_child(__file__, "old", name, n, fn, fs)
        _print(name, new, old, fine, fs)


if __name__ == "__main__":
    main()
