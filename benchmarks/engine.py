"""Engine benchmark (run by hand): speed and accuracy of the micro map, with baselines.

    python benchmarks/engine.py            # CPU, the issue's configuration
    python benchmarks/engine.py --quick    # smaller sizes, for a smoke run
    python benchmarks/engine.py --gpu      # see benchmarks/gpu.py (float64 and float32 on a GPU)

Measures, in one run and on the seed case nondimensionalised (Ω = 1):
  * gearjax default (exact switch): trajectory-meshes per second over a batch (median of 3
    timed runs), on every device gearjax sets up (the CPU's cores; docs/scaling.md) and, in
    a subprocess, on one device (``GEARJAX_CPU_DEVICES=1``); ``jax.vmap`` of the single-state
    call against the batch call; compile time; cost scaling in batch size and meshes;
  * scipy solve_ivp DOP853 with event location at rtol 1e-10, one trajectory at a time
    (timed on a subset, reported per trajectory-mesh);
  * diffrax diffeqsolve under vmap with Tsit5, a PID controller at rtol 1e-10 and jump_ts at
    mesh boundaries (kinks not located);
and the maximum error of each against a tight reference (scipy DOP853, rtol 1e-13, every
kink event-located; tests/reference.py). Accuracy of mesh_map is also measured over
random (state, parameter) cases covering forward, lost and back-side contact and Ω 0.1–3.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))


def _timeit(fn, repeats=3):
    """Median wall time of ``repeats`` runs (machine noise is about ±10 %)."""
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def _gearjax_rates(B, N):
    """(batch rate, vmap rate, compile s, batch result, max |vmap − batch|, devices)."""
    import jax
    import jax.numpy as jnp

    import gearjax as gj

    m = gj.presets.seed().nondim()
    rng = np.random.default_rng(0)
    ys = jnp.asarray(np.stack([rng.uniform(-1, 3, B), rng.uniform(-1, 1, B)], 1))
    run = jax.jit(lambda y: gj.iterate(m, y, N, last_only=True).y)  # a batch of states
    run_vmap = jax.jit(jax.vmap(lambda y: gj.iterate(m, y, N, last_only=True).y))
    t = time.perf_counter()
    run(ys).block_until_ready()
    compile_s = time.perf_counter() - t
    t_b = _timeit(lambda: run(ys).block_until_ready())
    y = np.asarray(run(ys))
    run_vmap(ys).block_until_ready()
    t_v = _timeit(lambda: run_vmap(ys).block_until_ready())
    diff = float(np.nanmax(np.abs(np.asarray(run_vmap(ys)) - y)))
    same = bool(np.array_equal(np.asarray(run_vmap(ys)), y, equal_nan=True))
    return (B * N / t_b, B * N / t_v, compile_s, y, diff if not same else 0.0, len(jax.devices()),
            same)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--gpu", action="store_true")
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--meshes", type=int, default=100)
    ap.add_argument("--diffrax-batch", type=int, default=1024)
    ap.add_argument("--scipy-trajectories", type=int, default=8)
    ap.add_argument("--accuracy-cases", type=int, default=200)
    ap.add_argument("--rates-only", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--warm-cache", action="store_true",
                    help="keep gearjax's compilation cache as found (default: a fresh one)")
    args = ap.parse_args()
    if args.gpu:
        import runpy

        sys.argv = [str(Path(__file__).with_name("gpu.py"))] + (["--quick"] if args.quick else [])
        runpy.run_path(sys.argv[0], run_name="__main__")
        return
    if args.rates_only:  # the one-device figures, in a process of their own
        import json

        r = _gearjax_rates(args.batch if not args.quick else 512,
                           args.meshes if not args.quick else 20)
        print(json.dumps({"batch": r[0], "vmap": r[1], "compile": r[2], "devices": r[5]}))
        return
    if not args.warm_cache:  # "compile" means a first run on a new machine
        import os
        import tempfile

        os.environ["GEARJAX_CACHE_DIR"] = tempfile.mkdtemp(prefix="gearjax-bench-cache-")
    if args.quick:
        args.batch, args.meshes, args.diffrax_batch = 512, 20, 64
        args.scipy_trajectories, args.accuracy_cases = 2, 20

    import jax

    if not args.gpu:
        jax.config.update("jax_platform_name", "cpu")
    import diffrax
    import jax.numpy as jnp
    from reference import mesh_map_ref, params

    import gearjax as gj

    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; float64 = "
          f"{jax.config.jax_enable_x64}")
    m = gj.presets.seed().nondim()
    B, N = args.batch, args.meshes
    rng = np.random.default_rng(0)
    ys = np.stack([rng.uniform(-1, 3, B), rng.uniform(-1, 1, B)], 1)
    P = params(m)
    T = 2 * np.pi / P["Om"]

    # ---------------- gearjax -----------------
    rate_gj, rate_gv, compile_s, y_gj, err_gv, n_dev, vmap_same = _gearjax_rates(B, N)
    import json
    import os
    import re
    import subprocess

    env = dict(os.environ, GEARJAX_CPU_DEVICES="1")
    env["XLA_FLAGS"] = re.sub(r"--xla_force_host_platform_device_count=\S+", "",
                              env.get("XLA_FLAGS", ""))
    one = json.loads(subprocess.run(
        [sys.executable, __file__, "--rates-only"] + (["--quick"] if args.quick else []),
        env=env, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1])
    run = jax.jit(lambda y: gj.iterate(m, y, N, last_only=True).y)
    ys_j = jnp.asarray(ys)
    run(ys_j).block_until_ready()  # for the scaling rows below
    t_gj = B * N / rate_gj

    # scaling: half batch, half meshes
    run_half = jax.jit(lambda y: gj.iterate(m, y, N // 2, last_only=True).y)
    run_half(ys_j).block_until_ready()
    t_halfN = _timeit(lambda: run_half(ys_j).block_until_ready())
    t_halfB = _timeit(lambda: run(ys_j[: B // 2]).block_until_ready())

    # ---------------- tight reference on a subset -----------------
    n_ref = args.scipy_trajectories
    ref_final = []
    for i in range(n_ref):
        y = ys[i].copy()
        for k in range(N):
            y, _, _ = mesh_map_ref(P, y, k)
        ref_final.append(y)
    ref_final = np.array(ref_final)
    err_gj = float(np.max(np.abs(y_gj[:n_ref] - ref_final)))

    # ---------------- scipy DOP853 with events, rtol 1e-10 -----------------
    def scipy_run(y):
        for k in range(N):
            y, _, _ = mesh_map_ref(P, y, k, rtol=1e-10, atol=1e-12, max_step=np.inf)
        return y

    t = time.perf_counter()
    sc_final = np.array([scipy_run(ys[i].copy()) for i in range(n_ref)])
    t_sc = time.perf_counter() - t
    rate_sc = n_ref * N / t_sc
    err_sc = float(np.max(np.abs(sc_final - ref_final)))

    # ---------------- diffrax, vmapped, Tsit5 + PID rtol 1e-10, jump_ts -----------------
    Bd = args.diffrax_batch

    def field(s, y, args_):
        k = jnp.floor(s / m.T).astype(int)
        sl = s - k * m.T
        u = y[0] - m.te(sl) - m.mesh_error(k)
        fu = u - jnp.clip(u, -1.0, 1.0)
        return jnp.stack([y[1], m.force(sl) - 2 * m.zeta * y[1] - m.stiffness(sl) * fu])

    jumps = jnp.arange(1, N) * T

    def dfx(y0):
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(field), diffrax.Tsit5(), 0.0, N * T, T / 50, y0,
            stepsize_controller=diffrax.PIDController(rtol=1e-10, atol=1e-12, jump_ts=jumps),
            saveat=diffrax.SaveAt(t1=True), max_steps=200_000)
        return sol.ys[0]

    run_d = jax.jit(jax.vmap(dfx))
    yd = jnp.asarray(ys[:Bd])
    run_d(yd).block_until_ready()
    t_d = _timeit(lambda: run_d(yd).block_until_ready(), repeats=1)
    y_d = np.asarray(run_d(yd))
    rate_d = Bd * N / t_d
    err_d = float(np.max(np.abs(y_d[:n_ref] - ref_final)))

    # ---------------- accuracy of mesh_map over random cases -----------------
    arng = np.random.default_rng(11)
    errs, visited = [], set()
    for _ in range(args.accuracy_cases):
        mm = gj.Model(
            Zp=5, Zg=7, Omega=arng.uniform(0.1, 3.0), zeta=arng.uniform(0.0, 0.1),
            Fm=arng.uniform(0.0, 1.0), kappa=arng.uniform(0, 0.3, 2), phi=arng.uniform(-3, 3, 2),
            e=arng.uniform(0, 0.3, 1), psi=arng.uniform(-3, 3, 1),
            delta_p=arng.uniform(-0.5, 0.5, 5), delta_g=arng.uniform(-0.5, 0.5, 7))
        y = np.array([arng.uniform(-4, 4), arng.uniform(-2.5, 2.5)])
        k = int(arng.integers(0, 35))
        ref, _, vis = mesh_map_ref(params(mm), y, k)
        visited |= vis
        errs.append(float(np.max(np.abs(np.asarray(gj.mesh_map(mm, y, k)) - ref))))
    errs = np.array(errs)

    # ---------------- report -----------------
    print()
    print(f"seed case, Omega = 1, batch {B} x {N} meshes (diffrax batch {Bd}, scipy {n_ref} "
          "trajectories; rates are per trajectory-mesh)")
    print(f"{'method':54s} {'traj-meshes/s':>14s} {'max |err|':>11s}")
    print(f"{'gearjax default (exact switch, batch, ' + str(n_dev) + ' devices)':54s} "
          f"{rate_gj:14.4g} {err_gj:11.2e}")
    same = "same bits" if vmap_same else f"max diff {err_gv:.1e}"
    print(f"{'gearjax under jax.vmap (' + same + ')':54s} {rate_gv:14.4g}")
    print(f"{'gearjax batch, one device (GEARJAX_CPU_DEVICES=1)':54s} {one['batch']:14.4g}")
    print(f"{'gearjax under jax.vmap, one device':54s} {one['vmap']:14.4g}")
    print(f"{'scipy solve_ivp DOP853 + events, rtol 1e-10 (per traj)':54s} {rate_sc:14.4g} "
          f"{err_sc:11.2e}")
    print(f"{'diffrax Tsit5 + PID rtol 1e-10 + jump_ts (vmap)':54s} {rate_d:14.4g} {err_d:11.2e}")
    print()
    print(f"ratio gearjax / scipy DOP853   : {rate_gj / rate_sc:10.1f}x   (target >= 1000x)")
    print(f"ratio gearjax / diffrax vmap   : {rate_gj / rate_d:10.1f}x   (target >= 30x)")
    print(f"gearjax rate (default)         : {rate_gj:10.4g}    "
          "(target >= 800,000 /s; median of 3)")
    print(f"gearjax rate (one device)      : {one['batch']:10.4g}")
    print(f"vmap / batch                   : {rate_gv / rate_gj:10.3f}     (target within 10 %)")
    print(f"gearjax compile + first run    : {compile_s:10.2f} s  (target <= 10 s)")
    print(f"scaling: time(N/2)/time(N) = {t_halfN / t_gj:.3f}, time(B/2)/time(B) = "
          f"{t_halfB / t_gj:.3f} (linear: 0.5)")
    print(f"mesh_map accuracy over {len(errs)} random cases (regions visited {sorted(visited)}, "
          f"Omega 0.1-3): max {errs.max():.2e}, median {np.median(errs):.2e} (target <= 1e-8)")


if __name__ == "__main__":
    main()
