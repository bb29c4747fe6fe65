"""Pseudo-arclength continuation of periodic orbits (issue 12, first part): gj.continue_orbit
against a closed-form branch, Liouville's formula for the multipliers, and period doublings
confirmed by simulation. Heavy (each branch compiles the forward-mode Jacobian of the
section map): those are marked slow."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj

ZETA, F, E1 = 0.05, 8.0, 0.5


def _closed_form(Om):
    # x'' + 2ζx' + (x − e(τ) − 1) = F, e = e1 cos Ωτ (contact never lost):
    # x = 1 + F + Re[e1 H e^{iΩτ}], H = 1/(1 − Ω² + 2iζΩ); the state at τ = 0
    H = 1 / (1 - Om**2 + 2j * ZETA * Om)
    return np.array([1 + F + (E1 * H).real, -Om * (E1 * H).imag])


@pytest.mark.slow
def test_linear_branch_is_the_closed_form_steady_state_and_obeys_liouville():
    z = np.zeros
    m = gj.Model(Zp=21, Zg=26, Omega=0.8, zeta=ZETA, Fm=F, kappa=(0.0,), e=(E1,), delta_p=z(21),
                 delta_g=z(26))
    br = gj.continue_orbit(m, _closed_form(0.8), "Omega", 1.2, ds=0.05, ds_max=0.1)
    assert br.attrs["stop_reason"] == "stop reached" and br.sizes["point"] > 10
    P, Y = br.param.values, br.y.values
    assert P.min() == pytest.approx(0.8) and P.max() >= 1.2
    for p, y in zip(P, Y):  # through the resonance at Ω = 1
        np.testing.assert_allclose(y, _closed_form(p), atol=1e-7)
    # det M = exp(−2ζ T) for one mesh: Liouville, a check of the monodromy
    det = np.prod(br.multiplier_abs.values, axis=1)
    np.testing.assert_allclose(det, np.exp(-2 * ZETA * 2 * np.pi / P), rtol=1e-10)
    assert np.all(br.stable.values) and json.loads(br.attrs["events"]) == []
    assert np.all(br.contact.values[:, 0] > 1 - 1e-12)  # forward contact all along


@pytest.mark.slow
def test_period_doublings_of_the_impacting_branch_confirmed_by_simulation():
    m = gj.presets.perfect_p2().nondim().replace(Omega=1.2)  # r = 1, κ = 0.3
    orb = gj.find_periodic_orbit(m, np.array([float(m.Fm) + 1.0, 0.0]), 1)
    br = gj.continue_orbit(m, orb, "Omega", 2.6, ds=0.02, ds_max=0.05)
    events = json.loads(br.attrs["events"])
    pd = [e for e in events if e["type"] == "period-doubling"]
    assert len(pd) == 2 and not [e for e in events if e["type"] == "neimark-sacker"]
    lo, hi = sorted(e["param"] for e in pd)
    # the located points have a multiplier at −1
    for e in pd:
        assert min(abs(complex(*mu) + 1) for mu in e["multipliers"]) < 1e-5
    # Liouville along the whole (impacting) branch, kinks included
    det = np.prod(br.multiplier_abs.values, axis=1)
    np.testing.assert_allclose(det, np.exp(-2 * float(m.zeta) * 2 * np.pi / br.param.values),
                               rtol=1e-10)
    # unstable between the doublings, stable outside
    P, stable = br.param.values, br.stable.values
    assert not np.any(stable[(P > lo + 1e-3) & (P < hi - 1e-3)])
    assert np.all(stable[(P < lo - 1e-3) | (P > hi + 1e-3)])
    # independent confirmation: shooting + Floquet on either side of the first doubling,
    # and simulation between the doublings settles on a period-2 motion
    for dp, inside in ((-1e-4, False), (1e-4, True)):
        mm = m.replace(Omega=lo + dp)
        o = gj.find_periodic_orbit(mm, orb.y, 1)
        fl = gj.floquet(mm, o)
        assert (np.min(np.real(fl.multipliers)) < -1) == inside
    mid = m.replace(Omega=0.5 * (lo + hi))
    mo = gj.classify(mid, np.array([float(m.Fm) + 1.0, 0.0]), n_transient=600, lyapunov=False)
    assert mo.label == "P-2"


def test_continue_orbit_refuses_bad_input():
    m = gj.presets.perfect_p2().nondim()
    y = np.array([1.3, 0.0])
    with pytest.raises(ValueError, match="param 'omega': continuation of a gj.Model takes one of"):
        gj.continue_orbit(m, y, "omega", 2.0)
    with pytest.raises(ValueError, match="ds must be a positive number"):
        gj.continue_orbit(m, y, "Omega", 2.5, ds=-0.1)
    with pytest.raises(ValueError, match="need ds_min <= ds <= ds_max"):
        gj.continue_orbit(m, y, "Omega", 2.5, ds=1.0)
    with pytest.raises(ValueError, match="equals the starting value"):
        gj.continue_orbit(m, y, "Omega", float(m.Omega))
    with pytest.raises(ValueError, match="one orbit"):
        gj.continue_orbit(m, np.zeros((2, 2)), "Omega", 2.5)
    with pytest.raises(TypeError, match="system must be"):
        gj.continue_orbit("gear", y, "Omega", 2.5)
    fs = gj.ForcedSystem(lambda t, y, a: y, 1.0, {"k": 1.0})
    with pytest.raises(ValueError, match="must be a key of its args dict"):
        gj.continue_orbit(fs, y, "B", 2.0)


@pytest.mark.slow
def test_doubled_branch_from_the_period_doubling_matches_simulation_and_sweeps():
    m = gj.presets.perfect_p2().nondim().replace(Omega=1.2)
    orb = gj.find_periodic_orbit(m, np.array([float(m.Fm) + 1.0, 0.0]), 1)
    br = gj.continue_orbit(m, orb, "Omega", 2.2, ds=0.02, ds_max=0.05)
    pd = [i for i, e in enumerate(json.loads(br.attrs["events"])) if e["type"] == "period-doubling"]
    # from the upper doubling down: the stable period-2 branch, to its fold
    b2 = gj.switch_branch(m, br, pd[1], 1.0, ds=0.01, ds_max=0.04, max_points=80)
    assert b2.attrs["n"] == 2
    P, Y, stable = b2.param.values, b2.y.values, b2.stable.values
    # Liouville for the period-2 map along the new branch
    np.testing.assert_allclose(np.prod(b2.multiplier_abs.values, axis=1),
                               np.exp(-2 * float(m.zeta) * 2 * 2 * np.pi / P), rtol=1e-10)
    # the fold of the period-2 branch (the end of its coexistence with P-1)
    folds = [e["param"] for e in json.loads(b2.attrs["events"]) if e["type"] == "fold"]
    fold = min(folds)
    assert 1.1 < fold < 1.8
    # a stable point near Ω = 2 is the attractor a simulation from elsewhere settles on
    i = int(np.argmin(np.where(stable, np.abs(P - 2.0), np.inf)))
    assert abs(P[i] - 2.0) < 0.05
    mo = gj.classify(m.replace(Omega=float(P[i])), np.array([float(m.Fm) + 1.0, 0.0]),
                     n_transient=800, lyapunov=False)
    assert mo.label == "P-2"
    assert np.min(np.linalg.norm(np.asarray(mo.points)[:4] - Y[i], axis=1)) < 1e-6
    # it is a period-2, not a period-1, orbit
    assert np.linalg.norm(np.asarray(gj.mesh_map(m.replace(Omega=float(P[i])), Y[i])) - Y[i]) > 1e-2
    # run-up / run-down sweeps: P-1 and P-2 coexist between the fold and the doubling
    step = 0.05
    vals = np.arange(1.1, 2.0 + 1e-9, step)
    sw = gj.sweep(m, "Omega", vals, "both")
    hyst = json.loads(sw.attrs["hysteresis"])
    lo, hi = max(hyst, key=lambda ab: ab[1] - ab[0])
    assert lo - step <= fold <= lo + 1e-9
    assert hi <= json.loads(br.attrs["events"])[pd[0]]["param"] <= hi + step + 1e-9


DUF = dict(delta=0.1, alpha=1.0, beta=0.05, gamma=0.5)


def _duffing_field(s, y, a):
    # x'' + δ x' + α x + β x³ = γ cos ωt in the phase s = ωt (period 2π in s)
    w = a["w"]
    acc = (DUF["gamma"] * jnp.cos(s) - DUF["delta"] * w * y[1] - DUF["alpha"] * y[0]
           - DUF["beta"] * y[0] ** 3) / w**2
    return jnp.stack([y[1], acc])


def _scipy_fold(y, w):
    """The fold from scipy alone: solve {P(y; ω) − y = 0, det(M − I) = 0} for (y, ω) with
    DOP853 (variational equations) and fsolve, from a starting guess."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import fsolve

    def rhs(s, z, w):
        x, v = z[0], z[1]
        Phi = z[2:].reshape(2, 2)
        acc = (DUF["gamma"] * np.cos(s) - DUF["delta"] * w * v - DUF["alpha"] * x
               - DUF["beta"] * x**3) / w**2
        A = np.array([[0.0, 1.0], [(-DUF["alpha"] - 3 * DUF["beta"] * x**2) / w**2,
                                   -DUF["delta"] / w]])
        return np.concatenate([[v, acc], (A @ Phi).reshape(-1)])

    def F(q):
        y0, w = q[:2], q[2]
        sol = solve_ivp(rhs, (0, 2 * np.pi), np.concatenate([y0, np.eye(2).reshape(-1)]),
                        args=(w,), method="DOP853", rtol=1e-12, atol=1e-13)
        z = sol.y[:, -1]
        M = z[2:].reshape(2, 2)
        return np.concatenate([z[:2] - y0, [np.linalg.det(M - np.eye(2))]])

    q = fsolve(F, np.concatenate([y, [w]]), xtol=1e-13)
    assert np.max(np.abs(F(q))) < 1e-9
    return q


def test_duffing_frequency_response_folds_match_scipy_and_the_middle_branch_is_unstable():
    fs = gj.ForcedSystem(_duffing_field, 2 * np.pi, {"w": 0.8}, steps_per_period=128,
                         name="Duffing")
    orb = gj.find_periodic_orbit(fs, np.array([1.0, 0.0]), 1)
    br = gj.continue_orbit(fs, orb, "w", 2.0, ds=0.05, ds_max=0.3, max_points=400)
    assert br.attrs["stop_reason"] == "stop reached"
    folds = [e for e in json.loads(br.attrs["events"]) if e["type"] == "fold"]
    assert len(folds) == 2
    for e in folds:
        q = _scipy_fold(np.array(e["state"]), e["param"])
        assert abs(q[2] - e["param"]) < 1e-6  # the fold's frequency, independently
        # at a fold one multiplier is +1
        assert min(abs(complex(*mu) - 1) for mu in e["multipliers"]) < 1e-4
    P, stable = br.param.values, br.stable.values
    w_hi, w_lo = folds[0]["param"], folds[1]["param"]
    assert w_hi > w_lo  # hardening: the upper branch folds back first
    # between the folds along the branch (the middle branch): unstable, a saddle (μ > 1)
    mid = np.zeros(len(P), bool)
    seen_hi = False
    for k in range(1, len(P)):
        if not seen_hi and P[k] < P[k - 1]:
            seen_hi = True
        if seen_hi and P[k] > P[k - 1]:
            break
        mid[k] = seen_hi and min(abs(P[k] - w_hi), abs(P[k] - w_lo)) > 1e-3
    assert mid.sum() >= 3
    assert not np.any(stable[mid])
    assert np.all(br.multiplier_abs.values[mid].max(axis=1) > 1.0)
    assert np.all(stable[(P < w_lo - 1e-3)][:3])


def test_closed_branch_is_one_lap_with_each_fold_and_grazing_once():
    # a perfect pair's period-2 orbit on an isola: the branch through Ω = 1.55 folds at
    # Ω ≈ 1.2591 and 1.7983 and comes back, so stop = 1.0 is never reached. Before closed
    # branches were recognised it went round until max_points (14 laps for 500 points),
    # each fold and grazing reported once a lap, the grazings up to 4e-6 apart.
    z = np.zeros
    m = gj.Model(Zp=21, Zg=26, Omega=1.55, zeta=0.05, Fm=0.1, kappa=(0.2,), e=(0.1,),
                 delta_p=z(21), delta_g=z(26))
    # near a point of the P-2 attractor gj.classify(m, [-1, 0]) settles on
    orb = gj.find_periodic_orbit(m, np.array([0.8935, -0.1492]), 2)
    assert bool(orb.converged)
    laps = []
    for ds, ds_max in ((0.01, 0.05), (0.007, 0.03)):  # different steps, different brackets
        br = gj.continue_orbit(m, orb, "Omega", 1.0, ds=ds, ds_max=ds_max, max_points=200)
        assert br.attrs["stop_reason"] == "closed branch"
        P, Y = br.param.values, br.y.values
        assert br.sizes["point"] < 100  # one lap (38 and 55 points)
        # the lap ends on its first point
        assert P[-1] == P[0] == pytest.approx(1.55) and np.array_equal(Y[-1], Y[0])
        events = json.loads(br.attrs["events"])
        folds = sorted(e["param"] for e in events if e["type"] == "fold")
        assert len(folds) == 2
        lo, hi = folds
        assert abs(lo - 1.2591) < 1e-4 and abs(hi - 1.7983) < 1e-4
        # the folds are the extremes of the parameter on the lap
        assert lo - 1e-9 <= P.min() < lo + 5e-3 and hi - 5e-3 < P.max() <= hi + 1e-9
        assert min(abs(complex(*mu) - 1) for e in events if e["type"] == "fold"
                   for mu in e["multipliers"]) < 1e-4
        # each grazing once: as many as changes of the impacts per period along the lap
        graz = [e for e in events if e["type"] == "grazing"]
        imp = br.impacts.values
        assert len(graz) == int(np.sum(imp[1:] != imp[:-1])) >= 2
        g = sorted(e["param"] for e in graz)
        assert np.min(np.diff(g)) > 1e-6
        assert {e["type"] for e in events} == {"fold", "grazing"}
        laps.append({(e["type"], round(e["param"], 3)): np.array(e["state"] + [e["param"]])
                     for e in events})
    # the same events from both step sequences; grazing located to event_tol (1e-8) in the
    # state and the parameter (folds: to event_tol in the parameter)
    assert laps[0].keys() == laps[1].keys()
    for key, u in laps[0].items():
        du = np.abs(u - laps[1][key])
        if key[0] == "grazing":
            assert du.max() < 5e-8
        else:
            assert du[-1] < 1e-9 and du.max() < 1e-6


@pytest.mark.slow
def test_continuation_through_the_grazing_band(monkeypatch):
    # The same isola next to its grazing at Ω ≈ 1.7279085, in steps of 1e-6 with no step
    # halving allowed (ds_min = ds). Before the engine counted a shallow contact episode
    # once, points of this band had 3 or 4 impacts per period where there are 2, the march
    # reported five grazings over 1.2e-5 in Ω and the corrector failed in their bisection.
    from reference_impacts import impacts_ref

    from gearjax._analyses import continuation as cont

    failures = []
    correct = cont._Corrector.correct

    def counted(self, u_pred, t):  # every corrector call, in the march and in the bisections
        out = correct(self, u_pred, t)
        if out[0] is None:
            failures.append(float(u_pred[-1]))
        return out

    monkeypatch.setattr(cont._Corrector, "correct", counted)
    z = np.zeros
    Og, zeta, Fm, e1 = 1.7279085, 0.05, 0.1, 0.1
    m = gj.Model(Zp=21, Zg=26, Omega=Og + 8e-6, zeta=zeta, Fm=Fm, kappa=(0.2,), e=(e1,),
                 delta_p=z(21), delta_g=z(26))
    orb = gj.find_periodic_orbit(m, np.array([0.98271, -0.14635]), 2)
    br = gj.continue_orbit(m, orb, "Omega", Og - 3e-6, ds=1e-6, ds_min=1e-6, ds_max=1e-6)
    assert br.attrs["stop_reason"] == "stop reached" and failures == []
    P, Y, imp = br.param.values, br.y.values, br.impacts.values
    assert np.all(np.diff(P) < 0) and br.sizes["point"] >= 10
    (graz,) = json.loads(br.attrs["events"])
    assert graz["type"] == "grazing"
    g = graz["param"]
    # the count changes once, at the located grazing: 2 above it, 1 below
    assert np.array_equal(imp, np.where(P > g, 2, 1)) and P.min() < g < P.max()
    # each point's count is the event-located one from its state
    for p, y, i in zip(P, Y, imp):
        assert impacts_ref(m.replace(Omega=float(p)), y, 2)[0].sum() == i
    # the grazing orbit touches: its free-flight peak (closed form) sits on u = 1
    c, s = 2 * zeta, np.linspace(1.9, 2.2, 300001)
    x0, v0 = graz["state"]
    x = x0 + Fm / c * s + (v0 - Fm / c) * (1 - np.exp(-c * s)) / c
    assert abs(np.max(x - e1 * np.cos(g * s)) - 1.0) < 1e-8
