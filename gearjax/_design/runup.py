"""Non-stationary runs: a run-up (or run-down) at a finite rate, and a load step (MODEL.md §7).

With a time-varying mesh frequency the mesh phase is φ(τ) = ∫ Ω dτ; stiffness, static error
and force harmonics are functions of φ, mesh k is φ ∈ [2πk, 2π(k+1)) and its pitch error δ_k
follows. `run_up` integrates the equation of motion with φ as the independent variable —
state (x̄, x̄', τ), d/dφ = (1/Ω(τ)) d/dτ — so every mesh is exactly one interval of φ with
its own δ_k. Within a mesh the backlash switch is integrated by an adaptive Dopri8 (diffrax,
PID control at ``rtol``), not located like the engine's kinks: its accuracy is measured
against the engine at a constant speed (tests: 1e-8 per 100 meshes at the default
tolerances) and stated. The inertial term of the nominal angular acceleration is neglected
(MODEL.md §7). `load_step` keeps the speed constant and changes the mean load at the start
of a mesh, so it runs on the exact engine.
"""

from __future__ import annotations

import json
import math

import numpy as np

__all__ = ["run_up", "load_step"]


def _model(system):
    from .._core.gearpair import GearPair
    from .._core.model import Model

    if isinstance(system, GearPair):
        return system.nondim(), float(system.omega_n)
    if isinstance(system, Model):
        return system, None
    raise TypeError(f"system must be a gj.GearPair or a gj.Model, got {type(system).__name__}")


def _harm1(coef, phase, phi):
    import jax.numpy as jnp

    n = jnp.arange(1, coef.shape[0] + 1, dtype=jnp.result_type(float))
    return jnp.sum(coef * jnp.cos(n * phi + phase))


def _meshes(omega0, rate, profile, duration):
    """(number of meshes, τ at the end): the meshes the phase covers until the end."""
    if profile is None:
        T = duration
        phi = omega0 * T + 0.5 * rate * T * T
    else:
        tau = np.linspace(0.0, duration, 20001)
        om = np.asarray([float(profile(t)) for t in tau])
        if not np.all(np.isfinite(om)) or np.any(om <= 0):
            raise ValueError("profile must give a finite, positive mesh frequency over the whole "
                             "duration (a speed that reverses sign or stops is not a run-up)")
        phi = float(np.trapezoid(om, tau))
        T = duration
    return max(1, int(math.floor(phi / (2 * math.pi)))), T


def _simulate(model, omega_fn, y0, n, spm, rtol, atol, k0=0):
    import diffrax
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    @eqx.filter_jit
    def run(model, y0):
        def rhs(phi, y, delta):
            x, v, tau = y[0], y[1], y[2]
            om = omega_fn(tau)
            k = 1.0 + _harm1(model.kappa, model.phi, phi)
            e = _harm1(model.e, model.psi, phi)
            F = model.Fm + _harm1(model.f, model.chi, phi)
            u = x - e - delta
            fu = u - jnp.clip(u, -1.0, 1.0)
            return jnp.stack([v, F - 2 * model.zeta * v - k * fu, jnp.ones_like(v)]) / om

        term = diffrax.ODETerm(rhs)
        frac = jnp.arange(spm) / spm

        def mesh(y, k):
            delta = model.mesh_error(k)
            p0 = 2 * jnp.pi * k
            ts = p0 + 2 * jnp.pi * frac
            sol = diffrax.diffeqsolve(
                term, diffrax.Dopri8(), t0=p0, t1=p0 + 2 * jnp.pi, dt0=2 * jnp.pi / 64, y0=y,
                args=delta, stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
                saveat=diffrax.SaveAt(ts=jnp.concatenate([ts, p0[None] + 2 * jnp.pi])),
                max_steps=4096, throw=False)
            ys = sol.ys
            ok = sol.result == diffrax.RESULTS.successful
            u = ys[:spm, 0] - jax.vmap(lambda p: _harm1(model.e, model.psi, p))(ts) - delta
            return jnp.where(ok, ys[-1], jnp.nan), (ys[:spm], u)

        ks = k0 + jnp.arange(n)
        return jax.lax.scan(mesh, y0, ks)

    return run(model, jnp.asarray(y0))


def run_up(system, omega=(1.5, 2.2), rate=None, *, profile=None, duration=None, y0=None,
           spm: int = 16, rtol: float = 1e-10, atol: float = 1e-12, n_transient: int = 300):
    """A run-up (or run-down) through the mesh frequency at a finite rate.

    **Arguments:**
    - ``system``: a `gj.Model` (``omega`` in Ω = ω_m/ω_n, ``rate`` dΩ/dτ) or a `gj.GearPair`
      (``omega`` in rad/s of the mesh frequency, ``rate`` in rad/s²).
    - ``omega=(start, stop)`` and ``rate`` (> 0; the sign follows stop − start): a linear
      ramp; or ``profile``: a JAX-traceable function of the time (τ for a Model, s for a
      GearPair) giving the mesh frequency, with its ``duration``.
    - ``y0``: the state at the start (default: the motion settled at the start speed,
      ``n_transient`` meshes of the engine from the static deflection + 1).
    - ``spm``: samples per mesh; ``rtol``/``atol``: the integrator's tolerances.

    **Returns:** an ``xarray.Dataset`` over (mesh, sample): ``x``, ``v``, ``tau`` (and ``t``
    in s for a pair); per mesh ``Omega`` (at the mesh start), ``amplitude`` (half the
    peak-to-peak of x̄ over the mesh), ``x_max``, ``x_min``, ``contact_loss`` and
    ``back_contact`` (fractions of the mesh's samples), ``impacts`` (entries into back-side
    contact); attrs ``jumps`` (the Ω where the amplitude over windows of the combination
    cycle jumps: `gj.sweep`'s rule) and the run's settings.
    """
    import jax.numpy as jnp
    import xarray as xr

    from .._core import validate as _validate
    from .._core.engine import iterate

    model, wn = _model(system)
    spm = _validate.count("spm", spm, 2)
    conv = (lambda w: w / wn) if wn else (lambda w: w)
    if profile is None:
        try:
            w0, w1 = (float(_validate.finite_array(f"omega[{i}]", omega[i], ndim=0)) for i in range(2))
        except (TypeError, IndexError):
            raise ValueError(f"omega must be (start, stop), got {omega!r}") from None
        if isinstance(rate, bool) or rate is None or not isinstance(rate, (int, float)) \
                or not math.isfinite(rate) or rate <= 0:
            raise ValueError(f"rate must be a positive number (the speed's rate of change; the "
                             f"direction follows omega), got {rate!r}")
        if w0 <= 0 or w1 <= 0 or w0 == w1:
            raise ValueError(f"omega must be two different positive mesh frequencies, got {omega!r}")
        O0, O1 = conv(w0), conv(w1)
        rt = float(rate) / wn ** 2 if wn else float(rate)
        rt = rt if O1 > O0 else -rt
        dur = (O1 - O0) / rt

        def omega_fn(tau):
            return O0 + rt * tau
        n, T = _meshes(O0, rt, None, dur)
    else:
        if not callable(profile):
            raise ValueError(f"profile must be a function of time giving the mesh frequency, got "
                             f"{profile!r}")
        dur = _validate.positive("duration", duration, "time units")
        dur_tau = dur * wn if wn else dur

        def omega_fn(tau):
            return conv(profile(tau / wn if wn else tau))
        n, T = _meshes(None, None, lambda t: float(omega_fn(t)), dur_tau)
        O0 = float(omega_fn(0.0))
    m0 = model.replace(Omega=O0)
    if y0 is None:
        y = jnp.asarray([float(model.Fm) + 1.0, 0.0])
        y = iterate(m0, y, int(n_transient), last_only=True).y
        y0 = np.asarray(y).reshape(-1)
        k0 = int(n_transient)
    else:
        y0, k0 = np.asarray(y0, float).reshape(2), 0
    _, (ys, u) = _simulate(model, omega_fn, np.array([y0[0], y0[1], 0.0]), n, spm, rtol, atol, k0)
    ys, u = np.asarray(ys), np.asarray(u)
    x, v, tau = ys[..., 0], ys[..., 1], ys[..., 2]
    Om = np.asarray([float(omega_fn(t)) for t in tau[:, 0]])
    lost, back = (np.abs(u) < 1), (u < -1)
    imp = np.sum(back[:, 1:] & ~back[:, :-1], axis=1) + np.r_[0, back[1:, 0] & ~back[:-1, -1]]
    amp = 0.5 * (x.max(1) - x.min(1))
    W = max(int(model.r), 8)
    win = np.array([0.5 * (x[i:i + W].max() - x[i:i + W].min()) for i in range(0, n - W + 1, W)])
    wom = Om[W // 2::W][:len(win)]
    jumps = []
    if len(win) >= 4:
        d = np.abs(np.diff(win))
        thr = max(10 * np.median(d), 0.25 * np.ptp(win), 1e-9)
        big = np.nonzero(d > thr)[0]
        # a jump spread over neighbouring windows is one jump: the largest step of each run
        runs = np.split(big, np.nonzero(np.diff(big) > 1)[0] + 1) if len(big) else []
        jumps = [float(0.5 * (wom[i] + wom[i + 1])) for i in (g[np.argmax(d[g])] for g in runs)]
    dims = ("mesh", "sample")
    data = {"x": (dims, x), "v": (dims, v), "tau": (dims, tau), "Omega": (("mesh",), Om),
            "amplitude": (("mesh",), amp), "x_max": (("mesh",), x.max(1)),
            "x_min": (("mesh",), x.min(1)), "contact_loss": (("mesh",), lost.mean(1)),
            "back_contact": (("mesh",), back.mean(1)), "impacts": (("mesh",), imp.astype(np.int32))}
    if wn:
        data["t"] = (dims, tau / wn)
        data["omega_m"] = (("mesh",), Om * wn)
    ds = xr.Dataset(data, coords={"mesh": k0 + np.arange(n), "sample": np.arange(spm)})
    from .._analyses.common import result_attrs

    ds.attrs.update(result_attrs(
        "run_up", system, jumps=json.dumps(jumps), window_meshes=W, duration_tau=float(T),
        rate=float(rate) if rate is not None else float("nan"), rtol=float(rtol), atol=float(atol),
        integrator="Dopri8 + PID in the mesh phase (adaptive; kinks not located)"))
    return ds


def load_step(system, Fm_after, *, at_mesh: int = 100, n_meshes: int = 400, y0=None,
              n_transient: int = 300, spm: int = 16):
    """A sudden change of the mean load at constant speed: ``Fm`` (the system's own units:
    F̄_m for a Model, N for a GearPair) becomes ``Fm_after`` at the start of mesh
    ``at_mesh`` (counted from the settled start). Runs on the exact engine. **Returns** an
    ``xarray.Dataset`` over (mesh, sample): ``x`` (DTE, units of b) and per mesh
    ``amplitude`` and ``Fm`` (nondimensional)."""
    import jax.numpy as jnp
    import xarray as xr

    from .._core import validate as _validate
    from .._core.engine import iterate, simulate
    from .._core.gearpair import GearPair

    at_mesh = _validate.count("at_mesh", at_mesh, 0)
    n_meshes = _validate.count("n_meshes", n_meshes, at_mesh + 1)
    F1 = float(_validate.finite_array("Fm_after", Fm_after, ndim=0))
    after = system.replace(Fm=F1)
    m0, m1 = _model(system)[0], _model(after)[0]
    k0 = 0
    if y0 is None:
        y = iterate(m0, jnp.asarray([float(m0.Fm) + 1.0, 0.0]), int(n_transient), last_only=True).y
        y0, k0 = np.asarray(y).reshape(-1), int(n_transient)
    parts = []
    y = jnp.asarray(y0)
    for model, k, n in ((m0, k0, at_mesh), (m1, k0 + at_mesh, n_meshes - at_mesh)):
        if n == 0:
            continue
        tr = simulate(model, y, n, samples_per_mesh=spm, start=k)
        parts.append((np.asarray(tr.x).reshape(n, spm), np.full(n, float(model.Fm))))
        y = jnp.asarray(iterate(model, y, n, start=k, last_only=True).y).reshape(-1)
    x = np.concatenate([p[0] for p in parts])
    F = np.concatenate([p[1] for p in parts])
    ds = xr.Dataset({"x": (("mesh", "sample"), x), "amplitude": (("mesh",), 0.5 * np.ptp(x, 1)),
                     "Fm": (("mesh",), F)},
                    coords={"mesh": k0 + np.arange(len(x)), "sample": np.arange(spm)})
    from .._analyses.common import result_attrs

    ds.attrs.update(result_attrs("load_step", system, at_mesh=int(at_mesh),
                                 Fm_after=F1, si=int(isinstance(system, GearPair))))
    return ds
