"""Multi-DOF benchmark (run by hand): the exact clearance engine on the rotor–bearing pair.

    python benchmarks/multidof.py            # the issue's configuration (about 3 min on 2 cores)
    python benchmarks/multidof.py --quick    # smaller sizes, for a smoke run

Measures, in one run, on the geared rotor–bearing pair of MODEL.md §8.1 built on the
``neighboring_p2`` mesh (Ω = 2, κ_1 = 0.3, r = 21) with μ_p = 0.6, μ_g = 0.9, γ_p = 2, γ_g = 3,
β_p = 0.4, β_g = 0.7 (ζ_p = ζ_g = 0.05), from random impacting states around the static
equilibrium (x̄ ± 3, ȳ_i ± (β_i + 1), velocities ± 2, ± 1, ± 1):

  * accuracy: the state after one mesh (each case from its own mesh k) and after 10 meshes of
    ``gj.iterate`` (the 6-d three-clearance engine) against tests/rb_reference.py's
    ``rb_flow`` (scipy DOP853, rtol 1e-12, every switch of every clearance event-located),
    with the switches the reference saw per clearance;
  * speed: trajectory-meshes per second of ``gj.iterate`` on the pair (6-d, three switching
    clearances, 3^3 = 27 region combinations sharing 2^3 = 8 tables) against the single mesh engine
    (``gj.iterate`` on the pair's own mesh, states (x̄, x̄')) on the same batch sizes and
    mesh counts, both jitted, compile excluded, median of 3; the time to build the pair's
    tables (part of every call) is shown on its own.

Prints the ratio pair/single per batch size with its target (>= 0.25) and PASS or MISS.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

TARGET = 0.25  # rate of the 6-d engine over the single mesh engine's, same batch and meshes


def _pair():
    import gearjax as gj

    return gj.RotorBearing(gj.presets.get("neighboring_p2").nondim(), mu_p=0.6, mu_g=0.9,
                           gamma_p=2.0, gamma_g=3.0, beta_p=0.4, beta_g=0.7)


def _states(rb, n, seed):
    """Random states around the static equilibrium, most of them impacting in every clearance."""
    rng = np.random.default_rng(seed)
    half = np.array([3.0, float(rb.beta_p) + 1.0, float(rb.beta_g) + 1.0, 2.0, 1.0, 1.0])
    return np.asarray(rb.static_state()) + rng.uniform(-1.0, 1.0, (n, 6)) * half


def _timeit(fn, repeats):
    """Median wall time of ``repeats`` runs."""
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def _fine_flow(rb, y, k, n, div=1024):
    """rb_flow's method with steps bounded by T/div instead of T/64 (tests/rb_reference.py's
    pieces): a brief excursion across a surface inside one step of T/64 is not missed."""
    from rb_reference import piecewise_flow, rb_params, rb_system

    P = rb_params(rb)
    T = 2 * np.pi / P["Om"]
    y = np.array(y, dtype=float)
    for j in range(n):
        clearances, field = rb_system(P, k + j)
        y, _ = piecewise_flow(clearances, field, y, T, None, max_step=T / div)
    return y


def accuracy(rb, n_cases, seed=3):
    """Max errors of the engine after 1 and 10 meshes against rb_flow and, where they exceed
    1e-9, against the finer `_fine_flow` as well; the switches per clearance the reference
    located over 10 meshes; the engine's mean impacts per clearance."""
    import jax.numpy as jnp
    from rb_reference import rb_flow

    import gearjax as gj

    Y = _states(rb, n_cases, seed)
    ks = np.random.default_rng(seed + 1).integers(0, 3 * int(rb.mesh.r), n_cases)
    y, k = jnp.asarray(Y), jnp.asarray(ks)  # one compilation serves both counts
    eng = {1: np.asarray(gj.iterate(rb, y, 1, start=k, last_only=True).y)}
    it10 = gj.iterate(rb, y, 10, start=k, last_only=True)
    eng[10] = np.asarray(it10.y)
    out = {n: [0.0, 0.0, []] for n in (1, 10)}  # rb_flow error, final error, rechecked cases
    switches = np.zeros(3, int)
    for i in range(n_cases):
        for n in (1, 10):
            log: list = []
            err = float(np.max(np.abs(eng[n][i] - rb_flow(rb, Y[i], int(ks[i]), n, log=log))))
            out[n][0] = max(out[n][0], err)
            if err > 1e-9:  # a brief excursion within one of the reference's steps?
                err = float(np.max(np.abs(eng[n][i] - _fine_flow(rb, Y[i], int(ks[i]), n))))
                out[n][2].append(i)
            out[n][1] = max(out[n][1], err)
            if n == 10:
                for e in log:
                    switches[e[2]] += 1
    return out, switches, np.asarray(it10.impacts).mean(0)


def _loop_rates(rb, Y, N, repeats, ns):
    """Trajectory-meshes per second of the two engines' mesh loops with their tables built
    beforehand (jitted, one device each, compile excluded): (pair, single mesh)."""
    import dataclasses

    import jax
    import jax.numpy as jnp

    import gearjax as gj
    from gearjax._core import clearance as cl
    from gearjax._core import engine as en

    form = rb.form()
    solver = gj.Solver(substeps=ns)
    tab = jax.jit(lambda f: cl.form_tables(f, ns))(form)
    pair = jax.jit(lambda t, z: cl.form_iterate(form, t, z, 0, jnp.asarray(N), solver)[0])
    model, s1 = en.resolve(rb.mesh, None)
    s1 = dataclasses.replace(s1, substeps=int(s1.substeps))
    tab1 = jax.jit(lambda m: en.tables(m, s1.substeps))(model)
    single = jax.jit(lambda t, y: en.iterate_impl(model, y, jnp.asarray(0), jnp.asarray(N), True,
                                                  s1, tab=t).y)
    out = []
    for run, t, y in ((pair, tab, jnp.asarray(Y)), (single, tab1, jnp.asarray(Y[:, [0, 3]]))):
        run(t, y).block_until_ready()
        out.append(Y.shape[0] * N / _timeit(lambda: run(t, y).block_until_ready(), repeats))
    return out[0], out[1]


def _iterate_rate(obj, Y, N, repeats, solver=None):
    """Trajectory-meshes per second of jitted ``gj.iterate`` as a user calls it (tables built
    in every call; a batch of the single mesh is spread over the devices)."""
    import jax
    import jax.numpy as jnp

    import gearjax as gj

    run = jax.jit(lambda y: gj.iterate(obj, y, N, last_only=True, solver=solver).y)
    y = jnp.asarray(Y)
    run(y).block_until_ready()
    return Y.shape[0] * N / _timeit(lambda: run(y).block_until_ready(), repeats)


def _table_time(rb, repeats):
    """(seconds to build the pair's coefficient tables, jitted, compile excluded; substeps;
    the number of combinations tabulated)."""
    import jax

    from gearjax._core import clearance as cl

    form = rb.form()
    ns = cl.form_substeps(form)
    build = jax.jit(lambda f: cl.form_tables(f, ns))
    jax.block_until_ready(build(form))
    return (_timeit(lambda: jax.block_until_ready(build(form)), repeats), ns,
            len(cl.form_regions(form)))


def speed(rb, batches, N, repeats):
    """Print the rates per batch size; True when every engine-loop ratio meets the target."""
    tab_s, ns, n_tab = _table_time(rb, repeats)
    print(f"\nspeed: {N} meshes, median of {repeats}, compile excluded; the pair's tables "
          f"({ns} substeps x {n_tab} combinations) take {tab_s:.3f} s per call")
    print(f"{'batch':>6s} {'pair loop':>11s} {'single loop':>12s} {'ratio':>6s}   "
          f"{'pair gj.iterate*':>16s} {'single gj.iterate':>17s} {'ratio':>6s}   "
          "(trajectory-meshes/s)")
    ok = True
    for B in batches:
        Y = _states(rb, B, seed=B)
        r_rb, r_1 = _loop_rates(rb, Y, N, repeats, ns)
        i_rb = B * N / (B * N / r_rb + tab_s)  # the same loop plus one table build per call
        i_1 = _iterate_rate(rb.mesh, Y[:, [0, 3]], N, repeats)
        ok &= r_rb / r_1 >= TARGET
        print(f"{B:6d} {r_rb:11.4g} {r_1:12.4g} {r_rb / r_1:6.3f}   {i_rb:16.4g} {i_1:17.4g} "
              f"{i_rb / i_1:6.3f}")
    print("* loop + one table build per call (what gj.iterate on the pair runs in one jit)")
    return ok


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--batches", type=int, nargs="+", default=[1024, 4096])
    ap.add_argument("--meshes", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--accuracy-cases", type=int, default=20)
    args = ap.parse_args()
    if args.quick:
        args.batches, args.meshes, args.accuracy_cases = [256], 50, 8

    import jax

    jax.config.update("jax_platform_name", "cpu")
    import gearjax  # noqa: F401  (turns on float64 before anything runs)

    print(f"jax {jax.__version__} on {jax.devices()[0].platform} ({len(jax.devices())} "
          f"devices); float64 = {jax.config.jax_enable_x64}")
    rb = _pair()
    print(f"pair: neighboring_p2 mesh (Omega = {float(rb.mesh.Omega):g}, r = {int(rb.mesh.r)}),"
          f" {rb.bearing_values()}")

    t = time.perf_counter()
    out, switches, impacts = accuracy(rb, args.accuracy_cases)
    t_acc = time.perf_counter() - t
    print(f"\naccuracy against rb_flow (scipy DOP853 rtol 1e-12, every switch an event, steps "
          f"<= T/64), {args.accuracy_cases} random impacting states ({t_acc:.0f} s):")
    for n, (e_ref, e_fin, redo) in out.items():
        note = (f"; cases {redo} redone with steps <= T/1024 (a brief excursion inside one "
                f"T/64 step), max {e_fin:.2e} against that") if redo else ""
        print(f"  max |error| after {n:2d} mesh(es): {e_ref:.2e}{note}")
    print("  (units of b and b per unit tau)")
    print(f"  switches the reference located over 10 meshes: mesh {switches[0]}, "
          f"pinion bearing {switches[1]}, gear bearing {switches[2]}; the engine's mean "
          f"impacts per case: {np.round(impacts, 2).tolist()}")

    ok = speed(rb, args.batches, args.meshes, args.repeats)
    print(f"\nengine-loop ratio pair / single mesh (target >= {TARGET}): "
          f"{'PASS' if ok else 'MISS'}")


if __name__ == "__main__":
    main()
