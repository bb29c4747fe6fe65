"""The gear pair's equation of motion integrated in the mesh phase, at a time-varying mesh
frequency (the run-up's integrator, MODEL.md §7; `gj.run_up` in gearjax/_design/runup.py
describes the method).

With a time-varying mesh frequency the mesh phase is φ(τ) = ∫ Ω dτ; the state is
(x̄, x̄', τ) and d/dφ = (1/Ω(τ)) d/dτ, so every mesh is exactly one interval of φ with its
own δ_k. Within a mesh every contact change is located: each contact region has a linear,
smooth equation, integrated by an adaptive Dopri8; every accepted step is searched for the
first contact change on its dense output (`contact_kink`) and a step with one is taken
again, from the same state, up to it. `phase_run` is the entry point (`GearSystem.speed_run`
calls it).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["harm1", "phase_program", "phase_run", "FORWARD", "LOST", "BACK"]


def harm1(coef, phase, phi):
    import jax.numpy as jnp

    n = jnp.arange(1, coef.shape[0] + 1, dtype=jnp.result_type(float))
    return jnp.sum(coef * jnp.cos(n * phi + phase))



_M = 4  # sampling subintervals of each step for the kink search (as the engine's substep)
_NEWTON = 8  # bracketed Newton iterations on the interpolant for a kink time
# An excursion of u beyond a boundary inside a step, shallower than this (units of b), is not
# taken as a contact change (the engine's tolerance on a boundary). Ignoring it changes the
# state by O(depth^1.5), < 1e-15; taking it would let a trajectory that touches a boundary
# tangentially switch back and forth at one instant without advancing.
_GRAZE = 1e-10
FORWARD, LOST, BACK = 1, 0, -1


def phase_field(model, omega_fn):
    """d/dψ of (x̄, x̄', τ), ψ the phase within the mesh, in contact region R (args (δ_k, R)):
    the linear equation of that region, smooth — its own extension past the region's
    boundary, so that a step that crosses a kink is still a step of a smooth equation (the
    crossing is located after)."""
    import jax.numpy as jnp

    def rhs(psi, y, args):
        delta, R = args
        x, v, tau = y[0], y[1], y[2]
        om = omega_fn(tau)
        k = 1.0 + harm1(model.kappa, model.phi, psi)
        F = model.Fm + harm1(model.f, model.chi, psi)
        u = x - harm1(model.e, model.psi, psi) - delta
        fu = jnp.where(R == LOST, 0.0, u - R)
        return jnp.stack([v, F - 2 * model.zeta * v - k * fu, jnp.ones_like(v)]) / om

    return rhs


def contact_kink(model, interp, t0, t1, R, delta):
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
        return interp.evaluate(t)[0] - harm1(model.e, model.psi, t) - delta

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
    s = jnp.stack([jnp.where(R == FORWARD, -1.0, 1.0), jnp.where(R == LOST, -1.0, 1.0)])
    en = jnp.stack([R >= 0, R <= 0])
    wb = s[:, None] * (ub - levels[:, None])
    end_out = wb > 0
    pk_out = (ext & (s[:, None] * da > 0) & (s[:, None] * (upk - levels[:, None]) > _GRAZE)
              & ~end_out)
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
    R_new = jnp.where(useA, jnp.where(R == FORWARD, LOST, FORWARD),
                      jnp.where(R == BACK, LOST, BACK))
    return has, t_star, R_new


def mesh_steps(solver, term, model, y, h, k, hmax, frac, rtol, atol, max_steps):
    """Mesh k, its phase ψ = φ − 2πk from 0 to 2π, in steps that never cross a contact
    change: a step of region R's equation is accepted by the error control, then searched
    for the first kink (`contact_kink`); if there is one, the step is taken again from the same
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
    u0 = y[0] - harm1(model.e, model.psi, p0) - delta
    R0 = jnp.where(u0 > 1.0, FORWARD, jnp.where(u0 < -1.0, BACK, LOST))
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
        found, tks, Rn = lax.cond(ok & ~pend, lambda: contact_kink(model, interp, t, t1, R, delta),
                                  lambda: (jnp.asarray(False), t1, R))
        adv = ok & ~found
        fac = jnp.clip(0.9 * jnp.where(err > 0, err, 1e-10) ** (-1.0 / 8.0), 0.2, 5.0)
        h = jnp.where(pend, h, jnp.where(found, h, hs * fac))
        inside = (ts > t) & (ts <= t1) & adv
        buf = jnp.where(inside[:, None], jax.vmap(interp.evaluate)(jnp.clip(ts, t, t1)), buf)
        imp = imp + (pend & (Rk == BACK)).astype(imp.dtype)
        return (jnp.where(adv, t1, t), jnp.where(adv, y1, y), h, jnp.where(pend, Rk, R),
                where(adv, st1, st), pend | (jump & ~adv), found, tks, Rn, n + 1, buf, imp)

    t, y, h, R, *_, buf, imp = lax.while_loop(cond, body, carry)
    return jnp.where(t >= p1, y, jnp.nan), h, buf, imp, R0, R


def phase_program(omega_fn, n, spm, rtol, atol, k0=0, hmax=2 * math.pi / 8):
    """The jitted run-up ``run(model, y0)`` of ``n`` meshes from mesh ``k0``, y0 = (x̄, x̄', τ):
    returns (end state, (samples (n, spm, 3), u at them, back-side entries per mesh))."""
    import diffrax
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    @eqx.filter_jit
    def run(model, y0):
        term = diffrax.ODETerm(phase_field(model, omega_fn))
        solver = diffrax.Dopri8()
        frac = jnp.arange(spm) / spm

        def mesh(carry, k):
            y, h, R_prev = carry
            y1, h, buf, imp, R0, R1 = mesh_steps(solver, term, model, y, h, k, hmax, frac, rtol,
                                                  atol, 4096)
            ts = 2 * jnp.pi * frac
            u = (buf[:, 0] - jax.vmap(lambda p: harm1(model.e, model.psi, p))(ts)
                 - model.mesh_error(k))
            # an entry into back-side contact at the mesh start (δ_k jumps there) is one too
            imp = imp + ((R0 == BACK) & (R_prev != BACK)).astype(imp.dtype)
            return (y1, h, R1), (buf, u, imp)

        ks = k0 + jnp.arange(n)
        return jax.lax.scan(mesh, (y0, jnp.asarray(2 * jnp.pi / 64), jnp.asarray(BACK)), ks)

    return run


def phase_run(model, omega_fn, n: int, y0, k0: int, spm: int, rtol: float, atol: float):
    """``n`` meshes of ``model`` from mesh ``k0`` at the mesh frequency ``omega_fn(τ)``,
    from the state y0 = (x̄, x̄') at τ = 0: numpy (samples (n, spm, 3) of (x̄, x̄', τ) at
    ψ = 2π j / spm of each mesh, u = x̄ − e − δ_k at them (n, spm), entries into back-side
    contact per mesh (n,), each located switch once)."""
    import jax.numpy as jnp

    n_h = max(model.kappa.shape[0], model.e.shape[0], model.f.shape[0], 1)
    hmax = min(2 * math.pi / 8, 1.0 / n_h)  # ≥ 4 kink samples per radian of every harmonic
    run = phase_program(omega_fn, n, spm, rtol, atol, k0, hmax)
    y0 = np.asarray(y0, float).reshape(-1)
    _, (ys, u, imp) = run(model, jnp.asarray([y0[0], y0[1], 0.0]))
    return np.asarray(ys), np.asarray(u), np.asarray(imp)
