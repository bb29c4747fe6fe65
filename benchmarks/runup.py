"""Run-up benchmark (run by hand; fresh processes with empty compilation caches).

    python benchmarks/runup.py            # five rates over Ω 1.1–2.3, perfect_p2 and neighboring_p2
    python benchmarks/runup.py --quick    # two rates

`gj.run_up` (every contact change located, no step across a kink) at dΩ/dτ = 1e-3, 3e-4,
1e-4, 3e-5, 1e-5 (324 to 32,467 meshes). Baseline in the same run: the run-up before issue
34, kept here (`_old_program`): the same Dopri8 in the mesh phase under diffrax's PID
controller at the same tolerances, stepping over the kinks without locating them. Each path
runs its rates in one fresh process (the first run includes most of the compilation); wall
and CPU seconds (the machine is shared: CPU seconds are the steadier figure). Accuracy, at
the fastest rate: every mesh of each path against an independent reference started from that
path's own state at the mesh start (`_reference_mesh`: scipy's DOP853 in time at rtol 1e-12,
every contact change and every extremum of u an event), the largest state error of the run.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from _cold import answer, cold_child, cpu_seconds

O0, O1 = 1.1, 2.3


def _model(name):
    import gearjax as gj

    return (gj.presets.perfect_p2() if name == "perfect_p2"
            else gj.presets.neighboring_p2()).nondim()


def _old_program(omega_fn, n, spm, rtol, atol, k0):
    """The old run-up's program: Dopri8 + PID over each mesh, the switch f(u) = u − clip(u)
    in the field, kinks not located (gearjax before issue 34)."""
    import diffrax
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from gearjax._design.runup import _harm1

    @eqx.filter_jit
    def run(model, y0):
        def rhs(phi, y, delta):
            x, v, tau = y[0], y[1], y[2]
            u = x - _harm1(model.e, model.psi, phi) - delta
            F = model.Fm + _harm1(model.f, model.chi, phi)
            k = 1.0 + _harm1(model.kappa, model.phi, phi)
            dv = F - 2 * model.zeta * v - k * (u - jnp.clip(u, -1.0, 1.0))
            return jnp.stack([v, dv, jnp.ones_like(v)]) / omega_fn(tau)

        frac = jnp.arange(spm) / spm

        def mesh(y, k):
            delta = model.mesh_error(k)
            p0 = 2 * jnp.pi * k
            ts = p0 + 2 * jnp.pi * frac
            sol = diffrax.diffeqsolve(
                diffrax.ODETerm(rhs), diffrax.Dopri8(), t0=p0, t1=p0 + 2 * jnp.pi,
                dt0=2 * jnp.pi / 64, y0=y, args=delta,
                stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
                saveat=diffrax.SaveAt(ts=jnp.concatenate([ts, p0[None] + 2 * jnp.pi])),
                max_steps=4096, throw=False)
            ok = sol.result == diffrax.RESULTS.successful
            u = sol.ys[:spm, 0] - jax.vmap(lambda p: _harm1(model.e, model.psi, p))(ts) - delta
            return jnp.where(ok, sol.ys[-1], jnp.nan), (sol.ys[:spm], u)

        return jax.lax.scan(mesh, y0, k0 + jnp.arange(n))

    return run


def _old_run_up(m, rate, spm=16, rtol=1e-10, atol=1e-12, n_transient=300):
    """`gj.run_up(m, (O0, O1), rate)` as it was: the same settling, the old program, the same
    result (impacts from the samples, as it counted them)."""
    import jax.numpy as jnp

    import gearjax as gj
    from gearjax._design.runup import _dataset, _meshes

    y = gj.iterate(m.replace(Omega=O0), jnp.asarray([float(m.Fm) + 1.0, 0.0]), n_transient,
                   last_only=True).y
    y0 = np.asarray(y).reshape(-1)
    n, _ = _meshes(O0, rate, None, (O1 - O0) / rate)

    def omega_fn(tau):
        return O0 + rate * tau

    run = _old_program(omega_fn, n, spm, rtol, atol, n_transient)
    _, (ys, u) = run(m, jnp.asarray([y0[0], y0[1], 0.0]))
    ys, u = np.asarray(ys), np.asarray(u)
    back = u < -1
    imp = np.sum(back[:, 1:] & ~back[:, :-1], axis=1) + np.r_[0, back[1:, 0] & ~back[:-1, -1]]
    return _dataset(m, None, omega_fn, ys, u, imp, n_transient)


def _runs(path, name, rates):
    """The child: each rate's run-up by ``path`` ("new": gj.run_up, "old": `_old_run_up`)."""
    import json

    import gearjax as gj

    m = _model(name)
    out = []
    for rate in rates:
        t, c = time.perf_counter(), cpu_seconds()
        ds = gj.run_up(m, (O0, O1), rate) if path == "new" else _old_run_up(m, rate)
        out.append({"rate": rate, "wall": time.perf_counter() - t, "cpu": cpu_seconds() - c,
                    "meshes": int(ds.sizes["mesh"]), "jumps": json.loads(ds.attrs["jumps"]),
                    "k0": int(ds["mesh"].values[0]),
                    "starts": np.stack([ds["x"].values[:, 0], ds["v"].values[:, 0]], 1).tolist()})
    return out


def _reference_mesh(m, rate, k0, j, y):
    """Mesh k0 + j of the ramp Ω = O0 + rate τ from the state y at its start: time as the
    variable, the phase φ = O0 τ + rate τ²/2 in closed form, scipy's DOP853 (rtol 1e-12) region
    by region with every contact change and every extremum of u a terminal event (steps of
    at most 1/16 mesh: u is monotone between stops). The state at the mesh end."""
    from scipy.integrate import solve_ivp

    assert m.e.shape[0] == 0 and m.f.shape[0] == 0  # u = x̄ − δ_k, F = F̄_m (these presets)
    kap, ph = np.asarray(m.kappa), np.asarray(m.phi)
    z, F, delta = float(m.zeta), float(m.Fm), float(m.mesh_error(k0 + j))
    n_k = np.arange(1, len(kap) + 1)

    def rhs(t, y, R):
        p = O0 * t + 0.5 * rate * t * t
        fu = 0.0 if R == 0 else y[0] - delta - R
        return [y[1], F - 2 * z * y[1] - (1 + np.sum(kap * np.cos(n_k * p + ph))) * fu]

    def event(fn, direction):
        fn.terminal, fn.direction = True, direction
        return fn

    def t_at(k):
        return (-O0 + math.sqrt(O0 * O0 + 4 * math.pi * rate * k)) / rate

    t, t_end, y = t_at(j), t_at(j + 1), np.asarray(y, float)
    u0 = y[0] - delta
    R, xdir = (1 if u0 > 1 else -1 if u0 < -1 else 0), -np.sign(y[1])
    while t < t_end:
        evs = [(event(lambda t, y: y[0] - delta - 1.0, -1 if R == 1 else 1), 1.0)] if R >= 0 else []
        if R <= 0:
            evs.append((event(lambda t, y: y[0] - delta + 1.0, 1 if R == -1 else -1), -1.0))
        evs.append((event(lambda t, y: y[1], xdir), None))  # u' = x̄' here: an extremum of u
        sol = solve_ivp(lambda t, y, R=R: rhs(t, y, R), (t, t_end), y, method="DOP853",
                        rtol=1e-12, atol=1e-14, events=[g for g, _ in evs],
                        max_step=(t_end - t_at(j)) / 16)
        t, y = sol.t[-1], sol.y[:, -1]
        if sol.status == 1:
            i = min((k for k, te in enumerate(sol.t_events) if len(te)),
                    key=lambda k: sol.t_events[k][0])
            t, y, lvl = sol.t_events[i][0], sol.y_events[i][0], evs[i][1]
            if lvl is None:
                xdir = -xdir
            else:
                R = (0 if R == 1 else 1) if lvl == 1.0 else (0 if R == -1 else -1)
                xdir = -np.sign(y[1])
    return y


def _accuracy(name, run):
    """The largest error of one mesh of ``run`` (a child's record) against `_reference_mesh`."""
    m = _model(name)
    X = np.asarray(run["starts"])
    return max(float(np.max(np.abs(_reference_mesh(m, run["rate"], run["k0"], j, X[j]) - X[j + 1])))
               for j in range(len(X) - 1))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--child", nargs=2)
    a = ap.parse_args()
    if a.child:
        return answer(a.child, {"runs": _runs})
    rates = [1e-3, 1e-4] if a.quick else [1e-3, 3e-4, 1e-4, 3e-5, 1e-5]
    for name in ("perfect_p2", "neighboring_p2"):
        new = cold_child(__file__, "runs", "new", name, rates)
        old = cold_child(__file__, "runs", "old", name, rates)
        print(f"{name}: run-ups over Ω {O0}–{O1}, each path in a fresh process (the first run "
              f"includes the compilation); baseline: the old path (steps over the kinks):")
        for r, b in zip(new, old):
            print(f"  rate {r['rate']:.0e}: {r['meshes']:6d} meshes, gj.run_up {r['wall']:6.2f} s "
                  f"(CPU {r['cpu']:6.2f} s), old {b['wall']:6.2f} s (CPU {b['cpu']:6.2f} s): "
                  f"x{b['cpu'] / r['cpu']:.2f} in CPU; jumps at Ω "
                  f"{np.round(r['jumps'], 3).tolist()}, old {np.round(b['jumps'], 3).tolist()}")
        t = time.perf_counter()
        e_new, e_old = _accuracy(name, new[0]), _accuracy(name, old[0])
        print(f"  rate {new[0]['rate']:.0e}, each of its {new[0]['meshes'] - 1} meshes against "
              "scipy DOP853 with events (rtol 1e-12) from the path's own state: largest error "
              f"gj.run_up {e_new:.1e}, old {e_old:.1e} ({time.perf_counter() - t:.0f} s)")


if __name__ == "__main__":
    main()
