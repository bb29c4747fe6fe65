"""A new system with two clearances, added by subclassing alone (issue 35, "Done when"):
a pinion on a mesh with backlash against a wheel whose bearing has radial play, run through
classify, shooting and Floquet, the Lyapunov spectrum, a diagram, basin fractions,
tracking, an operating map over two of its parameters and a shock study, each checked
against scipy's solve_ivp (DOP853, rtol 1e-11, stopped at the four switching surfaces).

The system is the one of docs/new_system.md (`test_the_page_defines_this_system` checks
that the page's code is this code)."""

import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

import gearjax as gj


# --- the new system: what a user writes ---------------------------------------------------
def dead_zone(u):
    """The force of a unit spring across a clearance of half width 1."""
    return jnp.where(u > 1, u - 1, jnp.where(u < -1, u + 1, 0.0))


def field(t, y, a):
    x1, x2, v1, v2 = y
    fm, fb = a["k1"] * dead_zone(x1 - x2), a["k2"] * dead_zone(x2)
    c = 2 * a["zeta"]
    return jnp.stack([v1, v2, a["F0"] + a["F"] * jnp.cos(t) - c * (v1 - v2) - fm,
                      fm + c * (v1 - v2) - fb - c * v2])


def side(u):
    """The column of a clearance at relative displacement u: 0, 1 (free) or 2."""
    return jnp.where(u > 1, 0, jnp.where(u < -1, 2, 1))


class MeshAndBearing(gj.ForcedSystem, gj.AbstractClearances):
    """A pinion (x1) driven by F0 + F cos t through a mesh with backlash against a wheel
    (x2) whose bearing has radial play; both clearances of half width 1, a housing stop
    at |y| = 8 (a state beyond it counts as diverged)."""

    def __init__(self, F=0.8, F0=0.3, zeta=0.05, k1=1.0, k2=0.6):
        surfaces = (lambda t, y, a: y[0] - y[1] - 1, lambda t, y, a: y[0] - y[1] + 1,
                    lambda t, y, a: y[1] - 1, lambda t, y, a: y[1] + 1)
        super().__init__(field, 2 * np.pi, dict(F=F, F0=F0, zeta=zeta, k1=k1, k2=k2),
                         switches=surfaces, bound=8.0, name="mesh and bearing")

    @property
    def clearances(self):
        return (gj.Clearance("mesh", ("forward", "lost", "back")),
                gj.Clearance("bearing", ("closed_plus", "free", "closed_minus")))

    def contact_side(self, y):
        return jnp.stack([side(y[0] - y[1]), side(y[1])])
# ------------------------------------------------------------------------------------------


P = dict(F=0.8, F0=0.3, zeta=0.05, k1=1.0, k2=0.6)
T = 2 * np.pi
ICS = np.array([[2.8, 1.5, 0.0, 0.0], [-1.0, -1.5, 0.5, 0.0], [1.0, 0.2, 1.0, -1.0],
                [0.0, 0.0, 0.0, 0.0]])
SETTINGS = gj.RunnerSettings(max_meshes=300, discover_meshes=60)
COLUMNS = ("mesh.forward", "mesh.lost", "mesh.back", "bearing.closed_plus", "bearing.free",
           "bearing.closed_minus")


# --- the independent reference ------------------------------------------------------------
def sp_field(p):
    def f(t, y):
        x1, x2, v1, v2 = y
        dz = lambda u: u - 1 if u > 1 else (u + 1 if u < -1 else 0.0)  # noqa: E731
        fm, fb, c = p["k1"] * dz(x1 - x2), p["k2"] * dz(x2), 2 * p["zeta"]
        return [v1, v2, p["F0"] + p["F"] * np.cos(t) - c * (v1 - v2) - fm,
                fm + c * (v1 - v2) - fb - c * v2]
    return f


def sp_flow(p, y, t0, t1, t_eval=None):
    """scipy DOP853 from t0 to t1, stopped at every crossing of a switching surface and
    restarted 1e-9 past it (the field is continuous); with t_eval, also the states there."""
    evs = [lambda t, y: y[0] - y[1] - 1, lambda t, y: y[0] - y[1] + 1,
           lambda t, y: y[1] - 1, lambda t, y: y[1] + 1]
    for e in evs:
        e.terminal = True
    f, t, y, out = sp_field(p), t0, np.asarray(y, float), []
    while t < t1:
        te = None if t_eval is None else t_eval[(t_eval >= t) & (t_eval <= t1)]
        s = solve_ivp(f, (t, t1), y, method="DOP853", rtol=1e-11, atol=1e-13, events=evs,
                      t_eval=te)
        out.append(np.asarray(s.y, float).reshape(4, -1).T)
        if s.status != 1:
            t, y = t1, _end(s, f, t1)
            break
        k = min((e[0], i) for i, e in enumerate(s.t_events) if len(e))[1]
        t, y = s.t_events[k][0], s.y_events[k][0]
        tn = min(t + 1e-9, t1)
        y = solve_ivp(f, (t, tn), y, method="DOP853", rtol=1e-11, atol=1e-13).y[:, -1]
        t = tn
    return y if t_eval is None else (y, np.concatenate(out))


def _end(s, f, t1):
    """The state at t1 of a solve that ran to t1 (t_eval, where given, must hold t1)."""
    assert s.t.size and s.t[-1] == t1, "t_eval must end at t1"
    return s.y[:, -1]


def sp_orbit(p, y):
    """The period-1 orbit's point from y: 60 periods, then Newton (fsolve) on the period map."""
    for _ in range(60):
        y = sp_flow(p, y, 0.0, T)
    return fsolve(lambda z: sp_flow(p, z, 0.0, T) - z, y, xtol=1e-12)


def sides(Y):
    u, w = Y[:, 0] - Y[:, 1], Y[:, 1]
    col = lambda x: np.where(x > 1, 0, np.where(x < -1, 2, 1))  # noqa: E731
    return np.stack([col(u), col(w)], 1)


@pytest.fixture(scope="module")
def ref():
    """The orbit, its multipliers (central finite-difference monodromy, h = 1e-3: the period
    map is smooth near an orbit that crosses every surface transversally; its error, the
    O(h²) truncation and the scipy map's noise (1e-9) over h, is about 1.5e-5 (the change
    from h = 1e-4)), the contact
    fractions sampled as gearjax samples them (16 a period) and densely (20000 a period),
    and the entries into contact per period."""
    y = sp_orbit(P, ICS[0])
    h = 1e-3
    M = np.stack([(sp_flow(P, y + h * e, 0, T) - sp_flow(P, y - h * e, 0, T)) / (2 * h)
                  for e in np.eye(4)], 1)
    mu = np.linalg.eigvals(M)
    t16 = T * np.arange(1, 17) / 16
    _, Y16 = sp_flow(P, y, 0.0, T, t16)
    dense = T * np.arange(20001) / 20000
    _, Yd = sp_flow(P, y, 0.0, T, dense)
    s16, sd = sides(Y16), sides(Yd)
    frac = lambda s: np.concatenate([np.mean(s[:, c, None] == np.arange(3), 0)  # noqa: E731
                                     for c in range(2)])
    entries = np.sum((sd[1:] != 1) & (sd[:-1] == 1))
    runs = [np.sum((sd[1:, c] == k) & (sd[:-1, c] != k)) for c in range(2) for k in range(3)]
    g16 = np.concatenate([Y16[:, 0] - Y16[:, 1], Y16[:, 1]])
    return dict(y=y, mu=mu[np.lexsort((mu.imag, -np.abs(mu)))], f16=frac(s16),
                fdense=frac(sd[1:]), entries=entries, runs=np.array(runs),
                margin=np.min(np.abs(np.abs(g16) - 1)))


# --- the tests ----------------------------------------------------------------------------
def test_the_page_defines_this_system():
    """docs/new_system.md's code is this file's system, so the page runs as it reads."""
    page = (Path(__file__).resolve().parent.parent / "docs" / "new_system.md").read_text()
    src = Path(__file__).read_text()
    mine = src.split("# --- the new system: what a user writes")[1].split("\n", 1)[1]
    mine = mine.split("# ----")[0]
    code = "\n".join(re.findall(r"```python\n(.*?)```", page, re.S))
    norm = lambda s: [ln.rstrip() for ln in s.splitlines() if ln.strip()]  # noqa: E731
    block = norm(mine)
    lines = norm(code)
    assert any(lines[i:i + len(block)] == block for i in range(len(lines))), \
        "docs/new_system.md must hold the system of tests/test_new_system.py verbatim"


def test_period_map_far_from_t0_is_the_period_map_at_0():
    """The period map of a system with switches at period 1000 (t ≈ 6283) equals the one at
    period 0 (the field is periodic): the events' root finding runs in the time since the
    period's start (absolute tolerances in t failed there, status NONFINITE)."""
    s = MeshAndBearing()
    y = jnp.array(ICS[0])
    step = jax.jit(lambda y, k: s.step(y, k))
    y0, st0 = step(y, 0)
    y1, st1 = step(y, 1000)
    assert int(st0) == int(st1) == gj.Status.OK
    ref = sp_flow(P, ICS[0], 0.0, T)
    assert np.max(np.abs(np.asarray(y0) - ref)) < 1e-8
    assert np.max(np.abs(np.asarray(y1) - ref)) < 1e-8


def test_contact_statistics_with_a_traced_step_count():
    """`contact_block` of a clearance system with n traced (the basins' device loop calls it
    so); the time fractions are those of the scipy trajectory at the same 16 instants."""
    from gearjax.internal import contact_block

    s = MeshAndBearing()
    y = jnp.array(ICS[:1])
    _, st, c, imp = jax.jit(lambda n: contact_block(s, y, 0, n))(2)
    _, Y = sp_flow(P, ICS[0], 0.0, 2 * T, T * np.arange(1, 33) / 16)
    s32 = sides(Y)
    want = np.concatenate([np.mean(s32[:, k, None] == np.arange(3), 0) for k in range(2)])
    assert int(st[0]) == gj.Status.OK
    np.testing.assert_array_equal(np.asarray(c[0]), want)
    assert int(imp[0]) == np.sum((s32[1:] != 1) & (s32[:-1] == 1)) + np.sum(
        (s32[0] != 1) & (np.asarray(s.contact_side(y[0])) == 1))


@pytest.mark.slow  # about 1 min: classify, shooting, Floquet, Lyapunov of one system
def test_classify_shooting_floquet_lyapunov(ref):
    s = MeshAndBearing()
    mo = gj.classify(s, jnp.array(ICS[0]), n_transient=150, n_keep=8)
    assert mo.label == "P-1"
    assert np.max(np.abs(mo.points[0] - ref["y"])) < 1e-7
    # per clearance: exactly scipy's sides at the same 16 instants a period (no sample
    # within 1e-6 of a surface), and within (intervals of the column)/16 of the dense ones
    assert ref["margin"] > 1e-6
    np.testing.assert_allclose(mo.contact, ref["f16"], atol=1e-12)
    assert np.all(np.abs(mo.contact - ref["fdense"]) <= ref["runs"] / 16 + 1e-4)
    assert mo.impacts == ref["entries"] == 3
    orbit = gj.find_periodic_orbit(s, mo.points[0], 1)
    assert orbit.converged and np.max(np.abs(np.asarray(orbit.y) - ref["y"])) < 1e-8
    fl = gj.floquet(s, orbit)
    mu = np.asarray(fl.multipliers)
    mu = mu[np.lexsort((mu.imag, -np.abs(mu)))]
    assert fl.stable and abs(np.abs(mu[0]) - np.abs(ref["mu"][0])) < 1e-5
    assert np.max(np.abs(mu - ref["mu"])) < 5e-5  # the finite differences' accuracy
    lam = gj.lyapunov_spectrum(s, orbit.y, 60, transient=0)
    want = np.log(np.abs(ref["mu"][0])) / T
    assert abs(lam.exponents[0] - want) <= lam.error[0] < 0.1 * abs(want)
    # Liouville: the exponents sum to the field's divergence, -3 (2 zeta) whatever the contacts
    assert abs(np.sum(lam.exponents) + 6 * P["zeta"]) < 1e-6


@pytest.mark.slow  # about 1 min
def test_bifurcation_diagram_labels_each_clearance(ref):
    s = MeshAndBearing()
    Fs = [0.79, 0.8, 0.81]
    ds = gj.bifurcation(s, "F", Fs, ics=ICS[:2], n_transient=150, n_keep=8)
    assert set(ds.label.values.ravel()) == {"P-1"}
    for F in Fs:
        want = ref["y"] if F == 0.8 else sp_orbit(dict(P, F=F), ref["y"])
        got = ds.y.sel(F=F).values[:, 0]
        assert np.max(np.abs(got - want)) < 1e-7
    for name, f in zip(COLUMNS, ref["f16"]):
        np.testing.assert_allclose(ds[f"contact_{name}"].sel(F=0.8).values, f, atol=1e-12)
    assert "contact_forward" not in ds


@pytest.mark.slow  # about 10 min on two shared cores: the basin runner of an adaptive ODE
@pytest.mark.skipif(len(jax.devices()) > 1, reason="the basin runner's shard_map over several "
                    "devices cannot trace diffrax's event root finding (lineax); one device "
                    "(pytest-xdist workers, GEARJAX_CPU_DEVICES=1) runs it")
def test_basins_tracking_operating_map_and_shocks(ref):
    s = MeshAndBearing()
    bf = gj.basin_fractions(s, ICS, settings=SETTINGS)
    assert list(bf.label.values) == ["P-1"] and float(bf.fraction[0]) == 1.0
    for y in ICS:  # scipy: every initial state ends on the orbit
        assert np.max(np.abs(sp_orbit(P, y) - ref["y"])) < 1e-8
    np.testing.assert_allclose(bf.points.values[0, 0], ref["y"], atol=0.05)
    tr = gj.track_attractors(s, "F", [0.79, 0.8, 0.81], ics=ICS, settings=SETTINGS)
    assert tr.sizes["attractor"] == 1 and bool(tr.present.all())
    op = gj.operating_map(s, {"F": [0.79, 0.81], "F0": [0.29, 0.31]}, ics=ICS, settings=SETTINGS,
                          desired=lambda a: a["micro_period"] == 1)
    total = op.fraction.fillna(0).sum("attractor") + op.diverged_fraction + op.unresolved_fraction
    np.testing.assert_allclose(total.values, 1.0, atol=1e-12)
    assert np.all(op.desired.values >= 0)
    labels = op.label.values
    assert all(labels[i, j, op.desired.values[i, j]] == "P-1" for i in range(2) for j in range(2))
    _shock(s, bf)


def _shock(s, bf):
    """The smallest kick of the pinion's speed that sends it past the housing stop: a
    bracket (below, above) whose ends scipy confirms (kept / beyond |y| = 8 at the 16
    instants a period at which the runner checks it)."""
    e = np.array([[0.0, 0.0, 1.0, 0.0]])
    sh = gj.shock_robustness(s, bf, 0, directions=e, max_shock=6.0, resolution=0.5, tol=0.02,
                             phases=[0])
    lo, hi = float(sh.shock_below[0, 0]), float(sh.shock[0, 0])
    assert int(sh.destination[0, 0]) == -1 and 0 < hi - lo <= 0.02
    y0 = np.asarray(sh.state[0], float)
    ts = T * np.arange(1, 16 * 100 + 1) / 16  # 100 periods: the kept one back on the orbit
    _, kept = sp_flow(P, y0 + lo * e[0], 0.0, ts[-1], ts)
    _, lost = sp_flow(P, y0 + hi * e[0], 0.0, ts[-1], ts)
    assert np.max(np.abs(kept)) < 8.0 and np.max(np.abs(kept[-1] - y0)) < 1e-3
    assert np.max(np.abs(lost)) > 8.0
