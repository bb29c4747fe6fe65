"""Non-stationary runs: a run-up (or run-down) at a finite rate, and a load step (MODEL.md §7).

With a time-varying mesh frequency the mesh phase is φ(τ) = ∫ Ω dτ; stiffness, static error
and force harmonics are functions of φ, mesh k is φ ∈ [2πk, 2π(k+1)) and its pitch error δ_k
follows. `run_up` integrates the equation of motion with φ as the independent variable —
state (x̄, x̄', τ), d/dφ = (1/Ω(τ)) d/dτ — so every mesh is exactly one interval of φ with
its own δ_k. Within a mesh every contact change is located, as the engine locates its kinks:
each region (forward contact, lost contact, back-side contact) has a linear, smooth equation,
which an adaptive Dopri8 (diffrax's stages, an error-controlled step at ``rtol``/``atol``)
integrates; every accepted step is searched for the first contact change on its dense output
(`_kink`), and a step with one is taken again, from the same state, up to it. So no step
crosses a kink and the error is that of a smooth equation at the tolerance, whatever the step
sequence (tests: against the engine at a constant speed, 1e-11 over 100 meshes at the
default tolerances and at ``rtol=1e-9``; mesh by mesh against scipy's DOP853 with events
at a varying speed). The inertial term of the nominal angular acceleration is neglected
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


def _values(fn, t):
    """fn at the times t (1-d): one vectorised call where fn broadcasts, else point by point."""
    import jax.numpy as jnp

    try:
        v = np.asarray(fn(jnp.asarray(t)), float)
    except Exception:  # a profile written for scalars only
        v = None
    if v is None or v.shape != t.shape:
        v = np.asarray([float(fn(ti)) for ti in t])
    return v


def _meshes(omega0, rate, profile, duration):
    """(number of meshes, τ at the end): the meshes the phase covers until the end."""
    if profile is None:
        T = duration
        phi = omega0 * T + 0.5 * rate * T * T
    else:
        tau = np.linspace(0.0, duration, 20001)
        om = _values(profile, tau)
        if not np.all(np.isfinite(om)) or np.any(om <= 0):
            raise ValueError("profile must give a finite, positive mesh frequency over the whole "
                             "duration (a speed that reverses sign or stops is not a run-up)")
        phi = float(np.trapezoid(om, tau))
        T = duration
    return max(1, int(math.floor(phi / (2 * math.pi)))), T


_M = 4  # sampling subintervals of each step for the kink search (as the engine's substep)
_NEWTON = 8  # bracketed Newton iterations on the interpolant for a kink time
# An excursion of u beyond a boundary inside a step, shallower than this (units of b), is not
# taken as a contact change (the engine's tolerance on a boundary). Ignoring it changes the
# state by O(depth^1.5), < 1e-15; taking it would let a trajectory that touches a boundary
# tangentially switch back and forth at one instant without advancing.
_GRAZE = 1e-10
_FORWARD, _LOST, _BACK = 1, 0, -1


def _field(model, omega_fn):
    """d/dψ of (x̄, x̄', τ), ψ the phase within the mesh, in contact region R (args (δ_k, R)):
    the linear equation of that region, smooth — its own extension past the region's
    boundary, so that a step that crosses a kink is still a step of a smooth equation (the
    crossing is located after)."""
    import jax.numpy as jnp

    def rhs(psi, y, args):
        delta, R = args
        x, v, tau = y[0], y[1], y[2]
        om = omega_fn(tau)
        k = 1.0 + _harm1(model.kappa, model.phi, psi)
        F = model.Fm + _harm1(model.f, model.chi, psi)
        u = x - _harm1(model.e, model.psi, psi) - delta
        fu = jnp.where(R == _LOST, 0.0, u - R)
        return jnp.stack([v, F - 2 * model.zeta * v - k * fu, jnp.ones_like(v)]) / om

    return rhs


def _kink(model, interp, t0, t1, R, delta):
    """The first contact change of region R's solution on the step (t0, t1]: ``(has, t*,
    R_new)``, as the engine searches a substep. u = x̄ − e − δ_k on the step's dense
    output is sampled at the ends of ``_M`` subintervals (value and slope); a subinterval
    is flagged when it ends outside R or when u has an extremum inside it (a slope sign
    change, refined by Newton) that lies outside R; the first flagged one brackets t*,
    found by bracketed Newton. Only t* matters, and to second order: the state there comes
    from a fresh step of R's smooth equation to t*, not from the interpolant."""
    import jax
    import jax.numpy as jnp
    from jax import lax

    def u(t):
        return interp.evaluate(t)[0] - _harm1(model.e, model.psi, t) - delta

    def du(t):
        return jax.jvp(u, (t,), (jnp.ones_like(t),))

    def ddu(t):
        return jax.jvp(lambda s: du(s)[1], (t,), (jnp.ones_like(t),))

    ts = t0 + (t1 - t0) * jnp.arange(_M + 1) / _M
    us, ds = jax.vmap(du)(ts)
    a, b, ua, ub, da, db = ts[:-1], ts[1:], us[:-1], us[1:], ds[:-1], ds[1:]
    ext = da * db < 0
    tpk = jnp.where(ext, a + (b - a) * da / jnp.where(ext, da - db, 1.0), 0.5 * (a + b))
    for _ in range(2):
        d1, d2 = jax.vmap(ddu)(tpk)
        tpk = jnp.clip(tpk - d1 / jnp.where(d2 != 0, d2, 1.0), a, b)
    upk = jax.vmap(u)(tpk)
    # the two boundaries: A (u = 1) and B (u = −1); w = s (u − level) > 0 is outside R
    levels = jnp.array([1.0, -1.0])
    s = jnp.stack([jnp.where(R == _FORWARD, -1.0, 1.0), jnp.where(R == _LOST, -1.0, 1.0)])
    en = jnp.stack([R >= 0, R <= 0])
    wb = s[:, None] * (ub - levels[:, None])
    end_out = wb > 0
    pk_out = ext & (s[:, None] * da > 0) & (s[:, None] * (upk - levels[:, None]) > _GRAZE) & ~end_out
    flag = en[:, None] & (end_out | pk_out)  # (boundary, subinterval)
    first = jnp.argmax(jnp.any(flag, 0))
    has = jnp.any(flag)
    hi = jnp.where(end_out[:, first], b[first], tpk[first])
    w_lo = jnp.minimum(s * (ua[first] - levels), 0.0)
    w_hi = jnp.where(end_out[:, first], wb[:, first], s * (upk[first] - levels))

    def locate(_):
        def one(sw, lvl, hi_, w_lo_, w_hi_):
            def newton(_, st):
                t, lo, hi = st
                w, dw = sw * (u(t) - lvl), sw * du(t)[1]
                lo, hi = jnp.where(w <= 0, t, lo), jnp.where(w > 0, t, hi)
                tn = t - w / jnp.where(dw != 0, dw, 1.0)
                return jnp.where((tn >= lo) & (tn <= hi), tn, 0.5 * (lo + hi)), lo, hi

            # the step's start may sit on this boundary (just switched there, or touching it):
            # the bracket starts just after it (as the engine's), so that a search for the
            # next crossing cannot converge onto the start and switch back without advancing
            lo = a[first] + jnp.where(first == 0, 1e-12, 0.0)
            t = lo + (hi_ - lo) * (-w_lo_) / jnp.maximum(w_hi_ - w_lo_, 1e-300)  # secant
            return lax.fori_loop(0, _NEWTON, newton, (t, lo, hi_))[0]

        return jax.vmap(one)(s, levels, hi, w_lo, w_hi)

    tk = lax.cond(has, locate, lambda _: jnp.stack([t1, t1]), None)
    tk = jnp.where(flag[:, first], tk, jnp.inf)
    useA = tk[0] <= tk[1]
    t_star = jnp.clip(jnp.minimum(tk[0], tk[1]), t0, t1)
    R_new = jnp.where(useA, jnp.where(R == _FORWARD, _LOST, _FORWARD),
                      jnp.where(R == _BACK, _LOST, _BACK))
    return has, t_star, R_new


def _mesh_steps(solver, term, model, y, h, k, hmax, frac, rtol, atol, max_steps):
    """Mesh k, its phase ψ = φ − 2πk from 0 to 2π, in steps that never cross a contact
    change: a step of region R's equation is accepted by the error control, then searched
    for the first kink (`_kink`); if there is one, the step is taken again from the same
    state to the kink, and the region switches there. Returns the state at the mesh end
    (NaN when it did not get there in ``max_steps``), the next step size, the samples at
    ψ = 2π frac, the entries into back-side contact, and the regions at the start and end."""
    import jax
    import jax.numpy as jnp
    from jax import lax

    delta = model.mesh_error(k)
    # the phase within the mesh, ψ = φ − 2πk ∈ [0, 2π] (the harmonics are 2π-periodic): the
    # kink times and the stage times keep their precision however many meshes have gone by
    p0, p1 = jnp.zeros((), y.dtype), jnp.asarray(2 * jnp.pi, y.dtype)
    ts = 2 * jnp.pi * frac
    u0 = y[0] - _harm1(model.e, model.psi, p0) - delta
    R0 = jnp.where(u0 > 1.0, _FORWARD, jnp.where(u0 < -1.0, _BACK, _LOST))
    buf = jnp.zeros((frac.shape[0], 3), y.dtype).at[0].set(y)
    st0 = solver.init(term, p0, p1, y, (delta, R0))
    where = lambda c, a, b: jax.tree_util.tree_map(lambda p, q: jnp.where(c, p, q), a, b)  # noqa: E731
    carry = (p0, y, h, R0, st0, jnp.asarray(True), jnp.asarray(False), p0, R0, 0, buf,
             jnp.asarray(0))

    def cond(c):  # a non-finite state ends the mesh at once (NaN out, as a failed solve)
        return (c[0] < p1) & (c[9] < max_steps) & jnp.all(jnp.isfinite(c[1]))

    def body(c):
        t, y, h, R, st, jump, pend, tk, Rk, n, buf, imp = c
        hs = jnp.where(pend, tk - t, jnp.minimum(jnp.minimum(h, hmax), p1 - t))
        t1 = jnp.where(pend, tk, jnp.where(hs >= p1 - t, p1, t + hs))
        y1, yerr, dense, st1, _ = solver.step(term, t, t1, y, (delta, R), st, jump)
        scale = atol + rtol * jnp.maximum(jnp.abs(y), jnp.abs(y1))
        err = jnp.sqrt(jnp.mean((yerr / scale) ** 2))
        ok = pend | (err <= 1.0)
        interp = solver.interpolation_cls(t0=t, t1=t1, **dense)
        found, tks, Rn = lax.cond(ok & ~pend, lambda: _kink(model, interp, t, t1, R, delta),
                                  lambda: (jnp.asarray(False), t1, R))
        adv = ok & ~found
        fac = jnp.clip(0.9 * jnp.where(err > 0, err, 1e-10) ** (-1.0 / 8.0), 0.2, 5.0)
        h = jnp.where(pend, h, jnp.where(found, h, hs * fac))
        inside = (ts > t) & (ts <= t1) & adv
        buf = jnp.where(inside[:, None], jax.vmap(interp.evaluate)(jnp.clip(ts, t, t1)), buf)
        imp = imp + (pend & (Rk == _BACK)).astype(imp.dtype)
        return (jnp.where(adv, t1, t), jnp.where(adv, y1, y), h, jnp.where(pend, Rk, R),
                where(adv, st1, st), pend | (jump & ~adv), found, tks, Rn, n + 1, buf, imp)

    t, y, h, R, *_, buf, imp = lax.while_loop(cond, body, carry)
    return jnp.where(t >= p1, y, jnp.nan), h, buf, imp, R0, R


def _program(omega_fn, n, spm, rtol, atol, k0=0, hmax=2 * math.pi / 8):
    """The jitted run-up ``run(model, y0)`` of ``n`` meshes from mesh ``k0``, y0 = (x̄, x̄', τ):
    returns (end state, (samples (n, spm, 3), u at them, back-side entries per mesh))."""
    import diffrax
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    @eqx.filter_jit
    def run(model, y0):
        term = diffrax.ODETerm(_field(model, omega_fn))
        solver = diffrax.Dopri8()
        frac = jnp.arange(spm) / spm

        def mesh(carry, k):
            y, h, R_prev = carry
            y1, h, buf, imp, R0, R1 = _mesh_steps(solver, term, model, y, h, k, hmax, frac, rtol,
                                                  atol, 4096)
            ts = 2 * jnp.pi * frac
            u = buf[:, 0] - jax.vmap(lambda p: _harm1(model.e, model.psi, p))(ts) - model.mesh_error(k)
            # an entry into back-side contact at the mesh start (δ_k jumps there) is one too
            imp = imp + ((R0 == _BACK) & (R_prev != _BACK)).astype(imp.dtype)
            return (y1, h, R1), (buf, u, imp)

        ks = k0 + jnp.arange(n)
        return jax.lax.scan(mesh, (y0, jnp.asarray(2 * jnp.pi / 64), jnp.asarray(_BACK)), ks)

    return run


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
    - ``spm``: samples per mesh; ``rtol``/``atol``: the integrator's tolerances (Dopri8 on
      each contact region's smooth equation; every contact change is located, so the error
      follows them: 1e-11 per 100 meshes against the engine at the defaults).

    **Returns:** an ``xarray.Dataset`` over (mesh, sample): ``x``, ``v``, ``tau`` (and ``t``
    in s for a pair); per mesh ``Omega`` (at the mesh start), ``amplitude`` (half the
    peak-to-peak of x̄ over the mesh), ``x_max``, ``x_min``, ``contact_loss`` and
    ``back_contact`` (fractions of the mesh's samples), ``impacts`` (entries into back-side
    contact, counted from the located switches: each once, whatever ``spm``); attrs ``jumps`` (the Ω where the amplitude over windows of the combination
    cycle jumps: `gj.sweep`'s rule) and the run's settings.
    """
    import jax.numpy as jnp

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
        n, T = _meshes(None, None, omega_fn, dur_tau)
        O0 = float(omega_fn(0.0))
    m0 = model.replace(Omega=O0)
    if y0 is None:
        y = jnp.asarray([float(model.Fm) + 1.0, 0.0])
        y = iterate(m0, y, int(n_transient), last_only=True).y
        y0 = np.asarray(y).reshape(-1)
        k0 = int(n_transient)
    else:
        y0, k0 = np.asarray(y0, float).reshape(2), 0
    n_h = max(model.kappa.shape[0], model.e.shape[0], model.f.shape[0], 1)
    hmax = min(2 * math.pi / 8, 1.0 / n_h)  # ≥ 4 kink samples per radian of every harmonic
    run = _program(omega_fn, n, spm, rtol, atol, k0, hmax)
    _, (ys, u, imp) = run(model, jnp.asarray([y0[0], y0[1], 0.0]))
    ds = _dataset(model, wn, omega_fn, np.asarray(ys), np.asarray(u), np.asarray(imp), k0)
    from .._analyses.common import result_attrs

    ds.attrs.update(result_attrs(
        "run_up", system, jumps=ds.attrs.pop("jumps"), window_meshes=ds.attrs.pop("window_meshes"),
        duration_tau=float(T), rate=float(rate) if rate is not None else float("nan"),
        rtol=float(rtol), atol=float(atol),
        integrator="Dopri8 in the mesh phase, each contact change located (a step never "
                   "crosses one)"))
    return ds


def _dataset(model, wn, omega_fn, ys, u, imp, k0):
    """The run-up's Dataset from the samples (mesh, sample, 3), u at them and the located
    back-side entries per mesh; attrs ``jumps`` and ``window_meshes``."""
    import xarray as xr

    n, spm = ys.shape[:2]
    x, v, tau = ys[..., 0], ys[..., 1], ys[..., 2]
    Om = _values(omega_fn, tau[:, 0])
    lost, back = (np.abs(u) < 1), (u < -1)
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
    ds.attrs.update(jumps=json.dumps(jumps), window_meshes=W)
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
