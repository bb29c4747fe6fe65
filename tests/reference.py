"""An independent reference for the micro map: scipy DOP853 with event location.

Written from MODEL.md directly (it does not use gearjax's engine): the equation is
integrated region by region, each piece stopped exactly at u = ±1 by scipy's event
finder, with the right-hand side evaluated from the model's harmonics in numpy.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp


def _harm(c, p, s, Om):
    n = np.arange(1, len(c) + 1)
    return float(np.sum(np.asarray(c) * np.cos(n * Om * s + np.asarray(p))))


def params(model):
    g = lambda a: np.asarray(a, dtype=float)  # noqa: E731
    return dict(Om=float(model.Omega), zeta=float(model.zeta), Fm=float(model.Fm),
                kappa=g(model.kappa), phi=g(model.phi), e=g(model.e), psi=g(model.psi),
                f=g(model.f), chi=g(model.chi), dp=g(model.delta_p), dg=g(model.delta_g))


def mesh_map_ref(P, y, k, rtol=1e-13, atol=1e-14, smooth_width=None, max_step=0.05):
    """One mesh from state y at the start of mesh k; returns (y_next, n_kinks, regions visited).

    scipy looks for events only as sign changes between steps, so ``max_step`` (in τ) bounds
    the steps: a brief excursion past u = ±1 inside one long step would be missed.
    """
    Om = P["Om"]
    T = 2 * np.pi / Om
    delta = P["dp"][k % len(P["dp"])] - P["dg"][k % len(P["dg"])]
    kk = lambda s: 1.0 + _harm(P["kappa"], P["phi"], s, Om)  # noqa: E731
    ee = lambda s: _harm(P["e"], P["psi"], s, Om)  # noqa: E731
    FF = lambda s: P["Fm"] + _harm(P["f"], P["chi"], s, Om)  # noqa: E731

    if smooth_width is not None:
        w = smooth_width

        def sp(z):
            return np.logaddexp(0.0, z)

        def rhs(s, y):
            u = y[0] - ee(s) - delta
            fu = w * (sp((u - 1) / w) - sp((-u - 1) / w))
            return [y[1], FF(s) - 2 * P["zeta"] * y[1] - kk(s) * fu]

        sol = solve_ivp(rhs, (0.0, T), y, method="DOP853", rtol=rtol, atol=atol)
        return sol.y[:, -1], 0, set()

    def region_of(u):
        return 1 if u > 1 else (-1 if u < -1 else 0)

    s0, y = 0.0, np.array(y, dtype=float)
    R = region_of(y[0] - ee(0.0) - delta)
    kinks = 0
    visited = {R}
    while s0 < T:
        def rhs(s, yy, R=R):
            if R == 0:
                force = 0.0
            else:
                force = kk(s) * (yy[0] - ee(s) - delta - R)
            return [yy[1], FF(s) - 2 * P["zeta"] * yy[1] - force]

        events = []
        if R >= 0:
            ev = lambda s, yy: yy[0] - ee(s) - delta - 1.0  # noqa: E731
            ev.terminal = True
            ev.direction = -1 if R == 1 else 1
            events.append(ev)
        if R <= 0:
            ev2 = lambda s, yy: yy[0] - ee(s) - delta + 1.0  # noqa: E731
            ev2.terminal = True
            ev2.direction = 1 if R == -1 else -1
            events.append(ev2)
        sol = solve_ivp(rhs, (s0, T), y, method="DOP853", rtol=rtol, atol=atol, events=events,
                        max_step=max_step)
        if sol.status == 1:
            # the earliest event ends this piece
            t_ev, y_ev = None, None
            for i, te in enumerate(sol.t_events):
                if len(te) and (t_ev is None or te[0] < t_ev):
                    t_ev, y_ev, which = te[0], sol.y_events[i][0], i
            # forward or back-side contact can only end in lost contact; lost contact ends
            # at u = +1 (event 0, forward) or u = -1 (event 1, back-side)
            R = 0 if R != 0 else (1 if which == 0 else -1)
            visited.add(R)
            s0, y = t_ev, y_ev
            kinks += 1
            if kinks > 200:
                raise RuntimeError("too many kinks in reference")
        else:
            y = sol.y[:, -1]
            s0 = T
    return y, kinks, visited


def varying_speed_dte(P, Om_fn, y0, k0, tau_end, tau_eval, rtol=1e-11, atol=1e-13):
    """The DTE x̄ and the mesh phase φ at ``tau_eval`` with a time-varying mesh frequency
    Ω(τ) = ``Om_fn(τ)`` (MODEL.md §7: stiffness and static error are functions of the phase
    φ = ∫ Ω dτ, mesh k is φ ∈ [2πk, 2π(k+1)) with its δ_k), from state ``y0`` at the start
    of mesh ``k0`` (φ = 2π k0 at τ = 0) to ``tau_end``.

    Forward contact only: the phase is a third state, each mesh ends at the event
    φ = 2π(k+1), and a sample where u = x̄ − e − δ leaves (1, ∞) raises (the records this
    makes are chosen to keep contact). Written from MODEL.md, not from gearjax's engine.
    """
    Zp, Zg = len(P["dp"]), len(P["dg"])
    n = lambda c: np.arange(1, len(c) + 1)  # noqa: E731
    kk = lambda ph: 1.0 + float(np.sum(P["kappa"] * np.cos(n(P["kappa"]) * ph + P["phi"])))  # noqa: E731
    ee = lambda ph: float(np.sum(P["e"] * np.cos(n(P["e"]) * ph + P["psi"])))  # noqa: E731
    tau_eval = np.asarray(tau_eval, dtype=float)
    xs = np.full(tau_eval.shape, np.nan)
    phs = np.full(tau_eval.shape, np.nan)
    s0, y, k = 0.0, np.array([y0[0], y0[1], 2 * np.pi * k0], dtype=float), k0
    while s0 < tau_end:
        delta = P["dp"][k % Zp] - P["dg"][k % Zg]

        def rhs(s, yy, delta=delta):
            u = yy[0] - ee(yy[2]) - delta
            return [yy[1], P["Fm"] - 2 * P["zeta"] * yy[1] - kk(yy[2]) * (u - 1.0), Om_fn(s)]

        ev = lambda s, yy, k=k: yy[2] - 2 * np.pi * (k + 1)  # noqa: E731
        ev.terminal, ev.direction = True, 1
        sol = solve_ivp(rhs, (s0, tau_end), y, method="DOP853", rtol=rtol, atol=atol,
                        events=[ev], dense_output=True)
        s1 = sol.t[-1]
        sel = (tau_eval >= s0) & (tau_eval < s1) if sol.status == 1 else \
            (tau_eval >= s0) & (tau_eval <= s1)
        if np.any(sel):
            z = sol.sol(tau_eval[sel])
            u = z[0] - np.array([ee(p) for p in z[2]]) - delta
            if np.any(u <= 1.0):
                raise RuntimeError("varying_speed_dte: contact lost; the reference is forward "
                                   "contact only")
            xs[sel], phs[sel] = z[0], z[2]
        if sol.status != 1:
            break
        s0, y, k = s1, sol.y_events[0][0], k + 1
    return xs, phs
