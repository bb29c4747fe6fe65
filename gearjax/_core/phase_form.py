"""A clearance system (`gearjax._core.clearance.Form`) integrated in the mesh phase, at a
time-varying mesh frequency: the run-up's integrator for systems of several coordinates
(MODEL.md §7, §8; the single mesh's is `gearjax._core.phase`, whose method this follows).

With a mesh frequency Ω(τ) the mesh phase is φ(τ) = ∫ Ω dτ; the state is (q, q', τ) and
d/dφ = (1/Ω(τ)) d/dτ, so every mesh is exactly one interval of φ with its own δ_k. Within
a mesh every switch of every clearance is located: each combination of regions has a
linear, smooth equation, integrated by an adaptive Dopri8; every accepted step is searched
for the first switch of any clearance on its dense output (`switch_on_step`) and a step with
one is taken again, from the same state, up to it. `form_phase_run` is the entry point
(`RotorBearingSystem.speed_run` calls it).
"""

from __future__ import annotations

import math

import numpy as np

from .phase import _GRAZE, _M, _NEWTON, harm1

__all__ = ["form_phase_run"]


def _field(form, omega_fn):
    """d/dψ of (q, q', τ) in regions R (C,) with offsets d (C,) (args (dmesh, R)): the
    linear equation of those regions, smooth (its own extension past the boundaries)."""
    import jax.numpy as jnp

    n = form.n
    meshed = jnp.asarray(form.meshed)
    sw = jnp.asarray(form.switching)
    m = form.mesh

    def rhs(psi, y, args):
        dmesh, R = args
        q, v, tau = y[:n], y[n:2 * n], y[2 * n]
        om = omega_fn(tau)
        k = 1.0 + harm1(m.kappa, m.phi, psi)
        e = harm1(m.e, m.psi, psi)
        F = m.Fm + harm1(m.f, m.chi, psi)
        u = form.a @ q - jnp.where(meshed, e, 0.0) - dmesh
        kj = form.stiff * jnp.where(meshed, k, 1.0)
        fu = jnp.where(sw, jnp.where(R == 0, 0.0, u - R * form.beta), u)
        Fj = kj * fu + form.damp * (form.a @ v)
        acc = (form.fdir * F - form.a.T @ Fj) / form.mass
        return jnp.concatenate([v, acc, jnp.ones(1, y.dtype)]) / om

    return rhs


def _contacts(form, y, psi, dmesh):
    """u_j (C,) at state y and phase ψ."""
    import jax.numpy as jnp

    e = harm1(form.mesh.e, form.mesh.psi, psi)
    return form.a @ y[:form.n] - jnp.where(jnp.asarray(form.meshed), e, 0.0) - dmesh


def switch_on_step(form, interp, t0, t1, R, dmesh):
    """The first switch of any clearance of regions R on the step (t0, t1]: ``(has, t*, j,
    R_j new)``, each clearance's u_j sampled on the step's dense output as the single
    mesh's `contact_kink` does, the earliest crossing over clearances and boundaries."""
    import jax
    import jax.numpy as jnp
    from jax import lax

    C = form.C
    sw = jnp.asarray(form.switching)
    beta = form.beta

    def u(t):
        return _contacts(form, interp.evaluate(t), t, dmesh)

    def du(t):
        return jax.jvp(u, (t,), (jnp.ones_like(t),))

    def ddu(t):
        return jax.jvp(lambda s: du(s)[1], (t,), (jnp.ones_like(t),))

    ts = t0 + (t1 - t0) * jnp.arange(_M + 1) / _M
    us, ds = jax.vmap(du)(ts)  # (M + 1, C)
    a, b = ts[:-1, None], ts[1:, None]
    ua, ub, da, db = us[:-1], us[1:], ds[:-1], ds[1:]
    ext = da * db < 0
    tpk = jnp.where(ext, a + (b - a) * da / jnp.where(ext, da - db, 1.0), 0.5 * (a + b))
    for _ in range(2):
        d1, d2 = jax.vmap(jax.vmap(lambda t, j: (ddu(t)[0][j], ddu(t)[1][j]),
                                   in_axes=(0, 0)), in_axes=(0, None))(tpk, jnp.arange(C))
        tpk = jnp.clip(tpk - d1 / jnp.where(d2 != 0, d2, 1.0), a, b)
    upk = jax.vmap(jax.vmap(lambda t, j: u(t)[j], in_axes=(0, 0)), in_axes=(0, None))(
        tpk, jnp.arange(C))  # (M, C)
    levels = jnp.stack([beta, -beta])  # (2, C): boundaries A (+β) and B (−β)
    s = jnp.stack([jnp.where(R == 1, -1.0, 1.0), jnp.where(R == 0, -1.0, 1.0)])
    en = jnp.stack([R >= 0, R <= 0]) & sw
    wb = s[:, None] * (ub[None] - levels[:, None])  # (2, M, C)
    end_out = wb > 0
    pk_out = (ext[None] & (s[:, None] * da[None] > 0)
              & (s[:, None] * (upk[None] - levels[:, None]) > _GRAZE) & ~end_out)
    flag = en[:, None] & (end_out | pk_out)  # (boundary, subinterval, clearance)
    first = jnp.argmax(jnp.any(flag, axis=(0, 2)))
    has = jnp.any(flag)
    hi = jnp.where(end_out[:, first], b[first], tpk[first])  # (2, C)
    w_lo = jnp.minimum(s * (ua[first] - levels), 0.0)
    w_hi = jnp.where(end_out[:, first], wb[:, first], s * (upk[first] - levels))

    def locate(_):
        def one(sw_, lvl, hi_, w_lo_, w_hi_, j):
            def newton(_, st):
                t, lo, hi = st
                uu, dd = du(t)
                w, dw = sw_ * (uu[j] - lvl), sw_ * dd[j]
                lo, hi = jnp.where(w <= 0, t, lo), jnp.where(w > 0, t, hi)
                tn = t - w / jnp.where(dw != 0, dw, 1.0)
                return jnp.where((tn >= lo) & (tn <= hi), tn, 0.5 * (lo + hi)), lo, hi

            lo = a[first, 0] + jnp.where(first == 0, 1e-12, 0.0)
            t = lo + (hi_ - lo) * (-w_lo_) / jnp.maximum(w_hi_ - w_lo_, 1e-300)
            return lax.fori_loop(0, _NEWTON, newton, (t, lo, hi_))[0]

        jj = jnp.broadcast_to(jnp.arange(C), (2, C))
        return jax.vmap(jax.vmap(one))(jnp.broadcast_to(s, (2, C)), levels, hi, w_lo, w_hi, jj)

    tk = lax.cond(has, locate, lambda _: jnp.full((2, C), t1), None)
    tk = jnp.where(flag[:, first], tk, jnp.inf)  # (2, C)
    flat = jnp.argmin(tk.reshape(-1))
    side, j = flat // C, flat % C
    t_star = jnp.clip(tk.reshape(-1)[flat], t0, t1)
    Rj = R[j]
    new = jnp.where(side == 0, jnp.where(Rj == 1, 0, 1), jnp.where(Rj == -1, 0, -1))
    return has, t_star, j, new


def mesh_steps(solver, term, form, y, h, k, hmax, frac, rtol, atol, max_steps, R_prev):
    """Mesh k, its phase ψ from 0 to 2π, in steps that never cross a switch (`gearjax.
    _core.phase.mesh_steps` for C clearances): (state at the mesh end, next step, samples
    at ψ = 2π frac, entries into contact per clearance (C,), regions at the start and end)."""
    import jax
    import jax.numpy as jnp
    from jax import lax

    delta = form.mesh.mesh_error(k)
    dmesh = jnp.asarray(form.meshed, y.dtype) * delta
    p0, p1 = jnp.zeros((), y.dtype), jnp.asarray(2 * jnp.pi, y.dtype)
    ts = 2 * jnp.pi * frac
    u0 = _contacts(form, y, p0, dmesh)
    R0 = jnp.where(u0 > form.beta, 1, jnp.where(u0 < -form.beta, -1, 0))
    R0 = jnp.where(jnp.asarray(form.switching), R0, 1)
    imp0 = ((R_prev == 0) & (R0 != 0)).astype(int)
    buf = jnp.zeros((frac.shape[0], y.shape[0]), y.dtype).at[0].set(y)
    st0 = solver.init(term, p0, p1, y, (dmesh, R0))
    where = lambda c, a, b: jax.tree_util.tree_map(lambda p, q: jnp.where(c, p, q), a, b)  # noqa: E731
    carry = (p0, y, h, R0, st0, jnp.asarray(True), jnp.asarray(False), p0, R0, 0, buf, imp0)

    def cond(c):
        return (c[0] < p1) & (c[9] < max_steps) & jnp.all(jnp.isfinite(c[1]))

    def body(c):
        t, y, h, R, st, jump, pend, tk, Rk, n, buf, imp = c
        hs = jnp.where(pend, tk - t, jnp.minimum(jnp.minimum(h, hmax), p1 - t))
        t1 = jnp.where(pend, tk, jnp.where(hs >= p1 - t, p1, t + hs))
        y1, yerr, dense, st1, _ = solver.step(term, t, t1, y, (dmesh, R), st, jump)
        scale = atol + rtol * jnp.maximum(jnp.abs(y), jnp.abs(y1))
        err = jnp.sqrt(jnp.mean((yerr / scale) ** 2))
        ok = pend | (err <= 1.0)
        interp = solver.interpolation_cls(t0=t, t1=t1, **dense)

        def search():
            has, tks, j, new = switch_on_step(form, interp, t, t1, R, dmesh)
            return has, tks, jnp.where(jnp.arange(form.C) == j, new, R)

        found, tks, Rn = lax.cond(ok & ~pend, search, lambda: (jnp.asarray(False), t1, R))
        adv = ok & ~found
        fac = jnp.clip(0.9 * jnp.where(err > 0, err, 1e-10) ** (-1.0 / 8.0), 0.2, 5.0)
        h = jnp.where(pend, h, jnp.where(found, h, hs * fac))
        inside = (ts > t) & (ts <= t1) & adv
        buf = jnp.where(inside[:, None], jax.vmap(interp.evaluate)(jnp.clip(ts, t, t1)), buf)
        imp = imp + (pend & (R == 0) & (Rk != 0)).astype(imp.dtype)
        return (jnp.where(adv, t1, t), jnp.where(adv, y1, y), h, jnp.where(pend, Rk, R),
                where(adv, st1, st), pend | (jump & ~adv), found, tks, Rn, n + 1, buf, imp)

    t, y, h, R, *_, buf, imp = lax.while_loop(cond, body, carry)
    return jnp.where(t >= p1, y, jnp.nan), h, buf, imp, R0, R


def form_phase_run(form, omega_fn, n: int, y0, k0: int, spm: int, rtol: float, atol: float):
    """``n`` meshes of ``form`` from mesh ``k0`` at the mesh frequency ``omega_fn(τ)``, from
    the state y0 (2n,) at τ = 0: numpy (samples (n, spm, 2n + 1) of (q, q', τ) at
    ψ = 2π j / spm of each mesh, the regions of the clearances at them (n, spm, C),
    entries into contact per mesh and clearance (n, C), each located switch once)."""
    import diffrax
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    m = form.mesh
    n_h = max(m.kappa.shape[0], m.e.shape[0], m.f.shape[0], 1)
    hmax = min(2 * math.pi / 8, 1.0 / n_h)

    @eqx.filter_jit
    def run(form, y0):
        term = diffrax.ODETerm(_field(form, omega_fn))
        solver = diffrax.Dopri8()
        frac = jnp.arange(spm) / spm

        def mesh(carry, k):
            y, h, R_prev = carry
            y1, h, buf, imp, R0, R1 = mesh_steps(solver, term, form, y, h, k, hmax, frac, rtol,
                                                  atol, 4096, R_prev)
            dmesh = jnp.asarray(form.meshed, y.dtype) * form.mesh.mesh_error(k)
            u = jax.vmap(lambda yy, p: _contacts(form, yy, p, dmesh))(buf, 2 * jnp.pi * frac)
            return (y1, h, R1), (buf, u, imp)

        ks = k0 + jnp.arange(n)
        R_init = jnp.ones(form.C, int)
        return jax.lax.scan(mesh, (y0, jnp.asarray(2 * jnp.pi / 64), R_init), ks)

    y0 = np.asarray(y0, float).reshape(-1)
    _, (ys, u, imp) = run(form, jnp.concatenate([jnp.asarray(y0), jnp.zeros(1)]))
    u = np.asarray(u)
    beta = np.asarray(form.beta)
    R = np.where(u > beta, 1, np.where(u < -beta, -1, 0))
    R = np.where(np.asarray(form.switching), R, 1)
    return np.asarray(ys), R, np.asarray(imp)
