"""An independent reference for the geared rotor–bearing pair (MODEL.md §8.1) and the single
mesh (§2): scipy's DOP853 at tight tolerance, stopped at every switch of every clearance.

Written from MODEL.md's equations in numpy; gearjax is used only to read the parameters of a
`RotorBearing` / `Model` as floats, never its engine. The nondimensional pair is

    x̄''                                      + F̄_h = F̄_m + F̃̄(τ)
    μ_p ȳ_p'' + 2ζ_p sqrt(μ_p γ_p) ȳ_p' + γ_p f_βp(ȳ_p) = −F̄_h
    μ_g ȳ_g'' + 2ζ_g sqrt(μ_g γ_g) ȳ_g' + γ_g f_βg(ȳ_g) = +F̄_h

with s = x̄ + ȳ_p − ȳ_g, F̄_h = k̄(τ) f(s − Δ(τ)) + 2ζ s', f(u) = u − clip(u, −1, 1),
f_β(u) = u − clip(u, −β, β), Δ(τ) = e(τ) + δ_k on mesh k. Each mesh is integrated on its own
(Δ jumps at mesh boundaries), in the time σ = τ − kT since the mesh began (the coefficients
are T-periodic), region by region: in each piece every clearance is on one side (contact
forward/back, bearing closed on either side) or free, and the piece integrates that region's
smooth linear field, continued past its surfaces, up to the first crossing of a surface
s − Δ = ±1, ȳ_p = ±β_p, ȳ_g = ±β_g out of it (a terminal scipy event, root-found on the
dense output). A bearing with β = 0 is a linear spring: no surface. (Integrating the clipped
field itself and stopping at the events loses the order of the step that crosses the kink:
local errors of 1e-10 at rtol 1e-12 were seen.) Steps are bounded by T/64 so that a brief
excursion across a surface inside one long step is not missed.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

RTOL, ATOL = 1e-12, 1e-14


def _floats(a):
    return np.atleast_1d(np.asarray(a, dtype=float))


def mesh_params(model) -> dict:
    """The §2 parameters of a `gj.Model` as floats and float arrays."""
    return dict(Om=float(model.Omega), zeta=float(model.zeta), Fm=float(model.Fm),
                kappa=_floats(model.kappa), phi=_floats(model.phi), e=_floats(model.e),
                psi=_floats(model.psi), f=_floats(model.f), chi=_floats(model.chi),
                dp=_floats(model.delta_p), dg=_floats(model.delta_g))


def rb_params(rb) -> dict:
    """The §8.1 parameters of a `RotorBearing` as floats (the mesh's as in `mesh_params`)."""
    P = mesh_params(rb.mesh)
    for n in ("mu_p", "mu_g", "gamma_p", "gamma_g", "zeta_p", "zeta_g", "beta_p", "beta_g"):
        P[n] = float(np.asarray(getattr(rb, n)))
    P["c_p"] = 2 * P["zeta_p"] * math.sqrt(P["mu_p"] * P["gamma_p"])
    P["c_g"] = 2 * P["zeta_g"] * math.sqrt(P["mu_g"] * P["gamma_g"])
    return P


def _harm(c, p, s, Om):
    """Σ_n c_n cos(n Ω s + p_n) at one time s."""
    n = np.arange(1, len(c) + 1)
    return float(np.dot(c, np.cos(n * Om * s + p)))


def _coefficients(P):
    """k̄(σ), e(σ), F̄_m + F̃(σ) as functions of the time σ since the mesh began."""
    Om = P["Om"]
    kk = lambda s: 1.0 + _harm(P["kappa"], P["phi"], s, Om)  # noqa: E731
    ee = lambda s: _harm(P["e"], P["psi"], s, Om)  # noqa: E731
    FF = lambda s: P["Fm"] + _harm(P["f"], P["chi"], s, Om)  # noqa: E731
    return kk, ee, FF


def _lin(u, b, R):
    """The dead-zone force u − clip(u, −b, b) continued from region R (+1: u > b, 0: free,
    −1: u < −b) across its surfaces: the smooth field of one region."""
    return u - R * b if R else 0.0


def _region(u, b):
    """The region of a clearance of half width b at u; a linear spring (b = 0) is +1."""
    return 1 if (b == 0 or u > b) else (-1 if u < -b else 0)


def delta_k(P, k):
    """The composite pitch error δ_k = δ_p,(k mod Zp) − δ_g,(k mod Zg) of mesh k."""
    return P["dp"][k % len(P["dp"])] - P["dg"][k % len(P["dg"])]


def rb_system(P, k):
    """Mesh k of the pair: the clearances [(u_j(σ, y), half width b_j)] (mesh, pinion bearing,
    gear bearing) and ``field(R)``, the first-order field f(σ, y) of the region tuple R."""
    kk, ee, FF = _coefficients(P)
    d, z2 = delta_k(P, k), 2 * P["zeta"]
    mp, mg, gp, gg, cp, cg = (P[n] for n in ("mu_p", "mu_g", "gamma_p", "gamma_g", "c_p", "c_g"))
    bp, bg = P["beta_p"], P["beta_g"]
    clearances = [(lambda s, y: y[0] + y[1] - y[2] - ee(s) - d, 1.0),
                  (lambda s, y: y[1], bp), (lambda s, y: y[2], bg)]

    def field(R):
        def f(s, y):
            x, yp, yg, vx, vp, vg = y
            Fh = kk(s) * _lin(x + yp - yg - ee(s) - d, 1.0, R[0]) + z2 * (vx + vp - vg)
            return [vx, vp, vg, FF(s) - Fh, (-Fh - cp * vp - gp * _lin(yp, bp, R[1])) / mp,
                    (Fh - cg * vg - gg * _lin(yg, bg, R[2])) / mg]
        return f

    return clearances, field


def single_system(P, k):
    """Mesh k of the single mesh (§2), state (x̄, x̄'), as `rb_system`."""
    kk, ee, FF = _coefficients(P)
    d, z2 = delta_k(P, k), 2 * P["zeta"]

    def field(R):
        def f(s, y):
            return [y[1], FF(s) - z2 * y[1] - kk(s) * _lin(y[0] - ee(s) - d, 1.0, R[0])]
        return f

    return [(lambda s, y: y[0] - ee(s) - d, 1.0)], field


def _events(clearances, R):
    """The surfaces that bound region R, as terminal scipy events that fire only on leaving
    it (so a piece may start exactly on the surface it entered by), with (clearance, side)."""
    evs, which = [], []
    for j, ((u, b), r) in enumerate(zip(clearances, R)):
        if b == 0:
            continue
        for side in (1, -1):
            if r == side or r == 0:
                ev = lambda s, y, u=u, c=side * b: u(s, y) - c  # noqa: E731
                ev.terminal, ev.direction = True, -side if r == side else side
                evs.append(ev)
                which.append((j, side))
    return evs, which


def _fill(out, sel, sol, t_eval):
    """States of a dense solution at the selected sample times."""
    if np.any(sel):
        out[sel] = sol(t_eval[sel]).T


def piecewise_flow(clearances, field, y, t1, t_eval=None, max_step=np.inf, log=None):
    """DOP853 from σ = 0 to t1, region by region: each piece integrates the smooth field of
    its region (continued past the surfaces, so the step that crosses one keeps its order)
    and ends at the first surface crossed out of the region; the next starts there.

    Returns (y(t1), states at the times t_eval ⊂ [0, t1] (len(t_eval), dim)). ``log``, a
    list, receives (σ, clearance, new region) of every switch."""
    t, y = 0.0, np.array(y, dtype=float)
    R = [_region(u(0.0, y), b) for u, b in clearances]
    t_eval = np.zeros(0) if t_eval is None else np.asarray(t_eval, dtype=float)
    out = np.full((t_eval.size, y.size), np.nan)
    for _ in range(10000):
        evs, which = _events(clearances, R)
        s = solve_ivp(field(tuple(R)), (t, t1), y, method="DOP853", rtol=RTOL, atol=ATOL,
                      events=evs or None, max_step=max_step, dense_output=True)
        if s.status < 0:
            raise RuntimeError(f"scipy failed: {s.message}")
        if s.status == 0:
            _fill(out, (t_eval >= t) & (t_eval <= t1), s.sol, t_eval)
            return s.y[:, -1], out
        te, i = min((e[0], i) for i, e in enumerate(s.t_events) if len(e))
        _fill(out, (t_eval >= t) & (t_eval <= te), s.sol, t_eval)
        j, side = which[i]
        R[j] = side if R[j] == 0 else 0
        if log is not None:
            log.append((te, j, R[j]))
        t, y = te, s.sol(te)
        if t >= t1:
            return y, out
    raise RuntimeError("more than 10000 switches in one mesh: a chattering motion?")


def _meshes(system, P, y0, k, n_meshes, t_eval, log):
    """Mesh after mesh from mesh k; t_eval in time since the start of mesh k."""
    T = 2 * np.pi / P["Om"]
    y = np.array(y0, dtype=float)
    t_eval = None if t_eval is None else np.asarray(t_eval, dtype=float)
    Y = None if t_eval is None else np.full((t_eval.size, y.size), np.nan)
    for j in range(n_meshes):
        clearances, field = system(P, k + j)
        loc = None
        if t_eval is not None:
            inside = (t_eval >= j * T) & (t_eval <= (j + 1) * T)
            loc = t_eval[inside] - j * T
        sub: list | None = [] if log is not None else None
        y, out = piecewise_flow(clearances, field, y, T, loc, max_step=T / 64, log=sub)
        if log is not None:
            log.extend((k + j, *e) for e in sub)
        if t_eval is not None:
            Y[inside] = out
    return y if t_eval is None else (y, Y)


def rb_flow(rb, y0, k, n_meshes=1, t_eval=None, log=None):
    """The rotor–bearing pair (a `RotorBearing`) from state y0 = (x̄, ȳ_p, ȳ_g, x̄', ȳ_p',
    ȳ_g') at the start of mesh k over ``n_meshes`` meshes.

    Returns the state at the start of mesh k + n_meshes; with ``t_eval`` (times since the
    start of mesh k, in [0, n_meshes T]) also the states there, (len(t_eval), 6). ``log``, a
    list, receives (mesh, σ, clearance, new region) of every switch: clearance 0 the mesh
    (s − Δ), 1 the pinion's bearing (ȳ_p), 2 the gear's (ȳ_g); region +1 above the clearance
    (u > β), 0 free, −1 below."""
    return _meshes(rb_system, rb_params(rb), y0, k, n_meshes, t_eval, log)


def single_flow(model, y0, k, n_meshes=1, t_eval=None, log=None):
    """The single mesh of §2 (a `gj.Model`) from (x̄, x̄') at the start of mesh k, as
    `rb_flow` (one clearance, 0: x̄ − Δ)."""
    return _meshes(single_system, mesh_params(model), y0, k, n_meshes, t_eval, log)


def linear_contact_system(rb):
    """The constant-coefficient system of the pair with the mesh in forward contact and both
    bearings closed (ȳ_p < −β_p, ȳ_g > β_g), for κ = e = F̃ = δ = 0: y' = A y + c."""
    P = rb_params(rb)
    z2, mp, mg = 2 * P["zeta"], P["mu_p"], P["mu_g"]
    a = np.array([1.0, 1.0, -1.0])  # s = a·q
    Kq = np.outer(a, a)
    Cq = z2 * np.outer(a, a) + np.diag([0.0, P["c_p"], P["c_g"]])
    Kq[1, 1] += P["gamma_p"]
    Kq[2, 2] += P["gamma_g"]
    # forces: mesh  −a (s − 1); bearings  −γ_p (ȳ_p + β_p), −γ_g (ȳ_g − β_g)
    rhs = a * 1.0 + np.array([P["Fm"], -P["gamma_p"] * P["beta_p"], P["gamma_g"] * P["beta_g"]])
    Minv = np.diag([1.0, 1.0 / mp, 1.0 / mg])
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3:, :3] = -Minv @ Kq
    A[3:, 3:] = -Minv @ Cq
    c = np.concatenate([np.zeros(3), Minv @ rhs])
    return A, c
