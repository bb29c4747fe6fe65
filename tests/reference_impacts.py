"""An independent count of the entries into contact (impacts): scipy DOP853 with event
location, written from MODEL.md (it does not use gearjax's engine).

The equation is integrated region by region; a piece ends where u = x̄ − e − δ reaches a
boundary of its region (scipy's terminal events, directed outwards). scipy sees an event
only as a sign change between two steps, so a shallow contact episode, shorter than a step,
would be missed: the turning points of u (u' = 0, non-terminal events) are checked too,
and one beyond a boundary means a crossing before it, located by Brent's method on the
dense output between the previous turning point and this one (u is monotone there). Right
after a crossing the trajectory moves into the new region, and the boundary it has just
crossed cannot be crossed again before u turns: the next piece first runs to that turning
point (an event finder started on the boundary would otherwise find the crossing just made
again, at rounding level — the chattering this reference exists to check the engine for).
"""

from __future__ import annotations

import numpy as np
from reference import _harm, params
from scipy.integrate import solve_ivp
from scipy.optimize import brentq


def _region(u):
    return 1 if u > 1 else (-1 if u < -1 else 0)


def impacts_ref(model, y, n_mesh, start=0, rtol=1e-12, atol=1e-14, max_step=0.05):
    """(impacts per mesh, state after ``n_mesh`` meshes, kinks [(τ, R_from, R_to)]) from
    state ``y`` at the start of mesh ``start``. At a mesh boundary the region follows the
    state when δ jumps; an entry into contact there counts as in the engine."""
    P = params(model)
    Om = P["Om"]
    T = 2 * np.pi / Om
    kk = lambda s: 1.0 + _harm(P["kappa"], P["phi"], s, Om)  # noqa: E731
    ee = lambda s: _harm(P["e"], P["psi"], s, Om)  # noqa: E731
    n = np.arange(1, len(P["e"]) + 1)
    de = lambda s: float(-np.sum(P["e"] * n * Om * np.sin(n * Om * s + P["psi"])))  # noqa: E731
    FF = lambda s: P["Fm"] + _harm(P["f"], P["chi"], s, Om)  # noqa: E731
    y = np.array(y, dtype=float)
    imps, kinks, R, fresh, d_prev = [], [], None, False, None
    for k in range(start, start + n_mesh):
        delta = P["dp"][k % len(P["dp"])] - P["dg"][k % len(P["dg"])]
        imp = 0
        if R is None or delta != d_prev:
            R_new = _region(y[0] - ee(0.0) - delta)
            imp += int(R == 0 and R_new != 0)
            R, fresh = R_new, False
        d_prev = delta
        s0, s1 = 0.0, T
        while s0 < s1:
            y, s0, R, fresh, hit = _piece(P, kk, ee, de, FF, delta, y, s0, s1, R, fresh,
                                          rtol, atol, max_step)
            if hit is not None:
                imp += int(hit[0] == 0)  # an entry: from lost contact
                kinks.append((k * T + s0, *hit))
                if len(kinks) > 200:
                    raise RuntimeError("impacts_ref: too many kinks")
        imps.append(imp)
    return np.array(imps), y, kinks


def _piece(P, kk, ee, de, FF, delta, y, s0, s1, R, fresh, rtol, atol, max_step):
    """One piece in region R from s0: (state, time, region, fresh, (R_from, R_to) or None)."""
    def rhs(s, yy):
        force = 0.0 if R == 0 else kk(s) * (yy[0] - ee(s) - delta - R)
        return [yy[1], FF(s) - 2 * P["zeta"] * yy[1] - force]

    def turn(s, yy):
        return yy[1] - de(s)

    kw = dict(method="DOP853", rtol=rtol, atol=atol, max_step=max_step)
    if fresh:  # just crossed a boundary: on to the turning point of u
        turn.terminal = True
        sol = solve_ivp(rhs, (s0, s1), y, events=[turn], **kw)
        return sol.y[:, -1], sol.t[-1], R, sol.status != 1, None  # (fresh on past s1)
    levels = [lvl for lvl in (1.0, -1.0) if (lvl == 1.0 and R >= 0) or (lvl == -1.0 and R <= 0)]
    events = []
    for lvl in levels:
        ev = lambda s, yy, lvl=lvl: yy[0] - ee(s) - delta - lvl  # noqa: E731
        ev.terminal = True
        ev.direction = (-1 if R == 1 else 1) if lvl > 0 else (1 if R == -1 else -1)  # outwards
        events.append(ev)
    sol = solve_ivp(rhs, (s0, s1), y, events=events + [turn], dense_output=True, **kw)
    t_hit, lvl_hit = None, None
    for i, lvl in enumerate(levels):
        if len(sol.t_events[i]) and (t_hit is None or sol.t_events[i][0] < t_hit):
            t_hit, lvl_hit = sol.t_events[i][0], lvl
    u_of = lambda s: sol.sol(s)[0] - ee(s) - delta  # noqa: E731
    prev = s0
    for tt in sol.t_events[-1]:  # a turning point beyond a boundary: a crossing within a step
        if t_hit is not None and tt >= t_hit:
            break
        uu = u_of(tt)
        out = [lvl for lvl in levels if (uu - lvl) * (lvl if R == 0 else -lvl) > 0]
        if out:
            t_hit = brentq(lambda s: u_of(s) - out[0], prev, tt, xtol=1e-15, rtol=1e-15)
            lvl_hit = out[0]
            break
        prev = tt
    if t_hit is None:
        return sol.y[:, -1], s1, R, False, None
    R_to = (1 if lvl_hit > 0 else -1) if R == 0 else 0
    return sol.sol(t_hit), t_hit, R_to, True, (R, R_to)
