"""Shocks (issue 27): the minimal fatal shock against a known basin boundary and against an
independent event-located solver, recovery times against the closed form of a linear
system, bad input."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj

C = 0.4


# The constructed system of test_basins: in X = x − φ(v), X' = X − X³, v' = −v; attractors
# (±1, 0), basins split exactly along the curve x = φ(v) (X = 0 is invariant), with
# φ(v) = c v² + A exp(−((v − v0)/w)²): the parabola of test_basins for A = 0 (TOY), and a
# bump on it (BAND) that puts a narrow band of the other basin across a line. One field for
# both (the parameters are traced): one compiled program.
def _toy(t, y, a):
    c, s, A, v0, w = a
    bump = A * jnp.exp(-(((y[1] - v0) / w) ** 2))
    X = y[0] - c * y[1] ** 2 - bump
    dv = -y[1]
    return jnp.stack([s * (X - X ** 3) + (2 * c * y[1] - 2 * (y[1] - v0) / w ** 2 * bump) * dv, dv])


def _toy_system(c=C, A=0.0, v0=0.0, w=1.0):
    return gj.ForcedSystem(_toy, 1.0, tuple(jnp.asarray(float(x)) for x in (c, 1.0, A, v0, w)),
                           steps_per_period=8, name="toy")


TOY = _toy_system()
KW = dict(discover_meshes=12, max_meshes=400)


@pytest.fixture(scope="module")
def toy_attractors():
    X, V = np.meshgrid(np.linspace(-1.5, 1.5, 8), np.linspace(-1.2, 1.2, 8))
    bf = gj.basin_fractions(TOY, np.stack([X.ravel(), V.ravel()], 1), **KW)
    return bf, int(np.argmax(bf["points_x"].values[:, 0]))


def _boundary_distance(theta):
    # from (1, 0) along (cos θ, sin θ): the first s with 1 + s cos θ − c (s sin θ)² = 0
    sn, cs = math.sin(theta), math.cos(theta)
    if abs(sn) < 1e-12:
        return -1 / cs if cs < 0 else math.inf
    return (cs + math.sqrt(cs ** 2 + 4 * C * sn ** 2)) / (2 * C * sn ** 2)


def test_fatal_shock_is_the_distance_to_the_known_boundary(toy_attractors):
    bf, plus = toy_attractors
    ds = gj.shock_robustness(TOY, bf, plus, directions="all", n_directions=16, max_shock=3.0,
                             tol=1e-6)
    th = 2 * np.pi * np.arange(16) / 16
    exact = np.array([_boundary_distance(t) for t in th])
    got = ds["shock"].values[0]
    inside = exact <= 3.0
    np.testing.assert_allclose(got[inside], exact[inside], atol=2e-6)
    assert np.all(np.isnan(got[~inside]))  # no fatal shock up to max_shock
    assert np.all(ds["destination"].values[0, inside] == 1 - plus)  # the other attractor
    assert np.all(ds["destination"].values[0, ~inside] == -3)
    # the minimal fatal shock: straight back across the boundary, size 1
    assert ds.attrs["mfs"] == pytest.approx(1.0, abs=2e-6)
    np.testing.assert_allclose(eval(ds.attrs["mfs_direction"]), [-1.0, 0.0], atol=1e-12)
    # torque shocks (±v): 1/sqrt(c) either way
    tq = gj.shock_robustness(TOY, bf, plus, max_shock=3.0, tol=1e-6)
    np.testing.assert_allclose(tq["shock"].values[0], 1 / math.sqrt(C), atol=2e-6)
    assert list(tq["direction"].values) == ["+v", "-v"]


def test_first_crossing_not_some_crossing(toy_attractors):
    # from (−1, 0) along θ = 20°: X(s) = −1 + s cos θ − c s² sin² θ turns positive at
    # s = 1.126 (the other basin) and negative again at s = 18.96: the line's far end is in
    # the attractor's own basin, so a bisection over [0, max_shock] alone would see no
    # crossing; the scan brackets the first one
    bf, plus = toy_attractors
    th = math.radians(20.0)
    e = np.array([[math.cos(th), math.sin(th)]])
    ds = gj.shock_robustness(TOY, bf, 1 - plus, directions=e, max_shock=20.0, tol=1e-7)
    A, B = C * math.sin(th) ** 2, math.cos(th)
    first = (B - math.sqrt(B * B - 4 * A)) / (2 * A)
    assert 1.1 < first < 1.2
    assert ds["shock"].values[0, 0] == pytest.approx(first, abs=1e-6)
    assert ds["destination"].values[0, 0] == plus
    # the deprecated n_scan: the old step max_shock / n_scan, with a warning
    with pytest.deprecated_call(match="n_scan is deprecated"):
        old = gj.shock_robustness(TOY, bf, 1 - plus, directions=e, max_shock=20.0, n_scan=32,
                                  tol=1e-7)
    assert old.attrs["resolution"] == 20.0 / 32
    assert old["shock"].values[0, 0] == pytest.approx(first, abs=1e-6)


# BAND: from (1, 0) along +v, X(s) = 1 − c s² − A exp(−((s − v0)/w)²) is negative on a
# band about 0.05 wide around s = 0.44 (the other basin) and again from s = 1/√c = 1.58 on.
# The band lies between two points of the old scan (32 steps of 0.125 up to max_shock 4:
# 0.375 and 0.5), which stepped over it to the wide crossing (1.5811), and a max_shock of 2
# (steps of 0.0625) found it: the answer depended on max_shock.
BAND_A, BAND_V0, BAND_W = 1.2, 0.4375, 0.05


def _band_edges():
    from scipy.optimize import brentq

    def X(s):
        return 1 - C * s * s - BAND_A * math.exp(-(((s - BAND_V0) / BAND_W) ** 2))

    return brentq(X, 0.2, BAND_V0, xtol=1e-14), brentq(X, BAND_V0, 0.8, xtol=1e-14), \
        brentq(X, 1.0, 2.0, xtol=1e-14)


def test_a_narrow_band_ahead_of_a_wide_one_is_found_whatever_max_shock():
    band = _toy_system(A=BAND_A, v0=BAND_V0, w=BAND_W)
    X, V = np.meshgrid(np.linspace(-1.5, 1.5, 8), np.linspace(-1.2, 1.2, 8))
    bf = gj.basin_fractions(band, np.stack([X.ravel(), V.ravel()], 1), **KW)
    plus = int(np.argmax(bf["points_x"].values[:, 0]))
    enter, leave, wide = _band_edges()
    assert leave - enter < 0.125 / 2 and 0.375 < enter < leave < 0.5  # missed by the old scan
    e = np.array([[0.0, 1.0]])
    runs = [gj.shock_robustness(band, bf, plus, directions=e, tol=1e-6)]
    # max_shock 2 and 8 run the first call's programs: nothing traced or compiled again
    import jax.monitoring

    seen = []

    def on(event, secs, **kw):
        if event.startswith("/jax/core/compile/"):
            seen.append(event)

    jax.monitoring.register_event_duration_secs_listener(on)
    try:
        runs += [gj.shock_robustness(band, bf, plus, directions=e, max_shock=ms, tol=1e-6)
                 for ms in (2.0, 8.0)]
    finally:
        jax.monitoring.unregister_event_duration_listener(on)
    assert seen == []
    ds = runs[0]  # the defaults: resolution 1e-3, max_shock 4
    assert ds.attrs["resolution"] == 1e-3 and ds.attrs["tol"] == 1e-6
    # the closed form's first crossing, to the tolerance (and the fixed step's error there,
    # measured 4e-7)
    assert ds["shock"].values[0, 0] == pytest.approx(enter, abs=2e-6)
    assert 0 < ds["shock"].values[0, 0] - ds["shock_below"].values[0, 0] <= 1e-6  # the bracket
    assert ds["destination"].values[0, 0] == 1 - plus
    # the same answer, to the last bit, when max_shock changes
    for other in runs[1:]:
        assert other["shock"].values[0, 0] == ds["shock"].values[0, 0]
        assert other["destination"].values[0, 0] == ds["destination"].values[0, 0]
    # a scan coarser than the band steps over it, to the wide crossing: the resolution is
    # what decides, and it is stated
    coarse = gj.shock_robustness(band, bf, plus, directions=e, resolution=0.125, tol=1e-6)
    assert coarse.attrs["resolution"] == 0.125
    assert coarse["shock"].values[0, 0] == pytest.approx(wide, abs=2e-6)


def _linear(zeta, w):
    def f(t, y, a):
        return jnp.stack([y[1], -2 * zeta * y[1] - y[0] + 0.5 * jnp.cos(w * t)])

    return gj.ForcedSystem(f, 2 * np.pi / w, None, steps_per_period=64, name="linear")


def test_recovery_time_of_a_linear_system_is_its_closed_form():
    zeta, w, eps = 0.05, 1.3, 0.01
    lin = _linear(zeta, w)
    bf = gj.basin_fractions(lin, np.array([[0.0, 0.0], [1.0, 0.5], [-1.0, 0.2]]))
    assert list(bf["label"].values) == ["P-1"]
    T = 2 * np.pi / w
    shocks = [0.5, 1.0, 2.0]
    ds = gj.recovery_time(lin, bf, shocks, directions="all", n_directions=8, eps=eps,
                          max_meshes=80)
    assert ds["recovered"].values.all() and np.all(ds["destination"].values == 0)
    # the deviation from the orbit is the free damped oscillator's, δ(t) = exp(A t) δ0:
    # its norm at every period from the matrix exponential (independent of the tool)
    from scipy.linalg import expm

    A = np.array([[0.0, 1.0], [-1.0, -2 * zeta]])
    Phi = expm(A * T)
    E = ds["direction_vector"].values
    for i, s in enumerate(shocks):
        for j in range(len(E)):
            d, n = s * E[j], 0
            while np.linalg.norm(d) >= eps:
                d, n = Phi @ d, n + 1
            assert ds["meshes"].values[i, 0, j] == n, (s, j)
        # and the closed form of the decay, log(shock/ε)/ζ: within one period, plus the
        # swing of the Euclidean norm about its envelope e^{−ζt} (a factor 1 ± ζ: ±1 in τ)
        t_exact = math.log(s / eps) / zeta
        t = ds["time"].values[i, 0]
        assert np.all((t >= t_exact - 1.0 / (1 - zeta))
                      & (t <= t_exact + T + 1.0 / (1 - zeta))), (s, t, t_exact)
        assert ds["median_meshes"].values[i] == pytest.approx(np.median(ds["meshes"].values[i]))
    # bigger shocks take longer: log(2)/ζ = 13.9 more per doubling, within a period
    dm = np.diff(ds["median_meshes"].values) * T
    np.testing.assert_allclose(dm, math.log(2) / zeta, atol=T)


def test_a_shock_it_does_not_survive_reports_where_it_goes(toy_attractors):
    bf, plus = toy_attractors
    ds = gj.recovery_time(TOY, bf, [0.5, 1.2], which=plus, directions=np.array([[-1.0, 0.0]]),
                          eps=1e-3, max_meshes=40)
    assert ds["recovered"].values[0, 0, 0] and not ds["recovered"].values[1, 0, 0]
    assert ds["destination"].values[1, 0, 0] == 1 - plus and ds["meshes"].values[1, 0, 0] == -1


@pytest.mark.parametrize("kw, msg", [
    (dict(which=5), "which must be an attractor index 0..1"),
    (dict(which="P-1"), "2 attractor"),
    (dict(directions=np.ones((3, 3))), r"directions must have shape \(m, 2\)"),
    (dict(directions=np.zeros((1, 2))), "directions must be finite and non-zero"),
    (dict(directions="up"), "directions must be 'torque', 'all' or an array"),
    (dict(max_shock=-1.0), "max_shock must be"),
    (dict(resolution=0.0), "resolution must be > 0"),
    (dict(resolution=5.0), "resolution must be <= max_shock = 4"),
    (dict(resolution=0.1, n_scan=8), "give resolution= .* or the deprecated n_scan=, not both"),
    (dict(phases=[3]), "phases must be mesh phases 0..0"),
])
def test_bad_input_is_named(toy_attractors, kw, msg):
    bf, _ = toy_attractors
    with pytest.raises(ValueError, match=msg):
        gj.shock_robustness(TOY, bf, **kw)


def test_an_attractor_of_another_system_is_refused(toy_attractors):
    bf, _ = toy_attractors
    other = _toy_system(c=0.5)
    with pytest.raises(ValueError, match="computed for another system or other parameter values"):
        gj.shock_robustness(other, bf)
    with pytest.raises(ValueError, match="attractor must be a result of gj.basins"):
        gj.shock_robustness(TOY, {"catalogue": "[]"})
    with pytest.raises(ValueError, match="shocks must be shock sizes >= 0"):
        gj.recovery_time(TOY, bf, [-1.0])


@pytest.mark.slow
def test_gear_fatal_shock_against_an_independent_solver():
    # the bistable pair's P-1: its torque MFS from the tool; just below it the reference
    # solver (event-located scipy, tests/reference.py) stays on P-1, just above it leaves
    from reference import mesh_map_ref, params

    m = gj.presets.bistable().nondim()
    rng = np.random.default_rng(0)
    bf = gj.basin_fractions(m, np.stack([rng.uniform(-2, 4, 128), rng.uniform(-2, 2, 128)], 1))
    a = [i for i, lab in enumerate(bf["label"].values) if lab == "P-1"][0]
    ds = gj.shock_robustness(m, bf, a, tol=1e-5)
    P = params(m)
    y_star = ds["state"].values[0]
    for j, sign in enumerate((1.0, -1.0)):
        s = ds["shock"].values[0, j]
        assert np.isfinite(s)
        ends = []
        for size in (s - 2e-4, s + 2e-4):
            y = y_star + np.array([0.0, sign * size])
            for k in range(300):
                y, _, _ = mesh_map_ref(P, y, k, rtol=1e-11, atol=1e-12)
            ends.append(np.linalg.norm(y - y_star))
        assert ends[0] < 1e-4 < 0.05 < ends[1]  # below: back on P-1; above: elsewhere


# ---------------------------------------------------------------------------------------
# non-stationary runs
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("rtol", [1e-10, 1e-9])
def test_run_up_at_constant_speed_is_the_engine(rtol):
    # a "profile" that does not change: the phase integration against the exact engine,
    # with pitch deviations (r = 21) and contact lost in part of the mesh. At the default
    # rtol and at a coarser one (another step sequence: the kinks fall elsewhere in the
    # steps) the bound holds because every contact change is located, not by where the
    # steps happen to land (before: 4.6e-8 and 1.8e-8 here, with the steps over the kinks)
    from gearjax._core.engine import iterate

    m = gj.presets.neighboring_p2().nondim()  # Ω = 2: the N-2, contact lost every other mesh
    ds = gj.run_up(m, profile=lambda t: 2.0 + 0.0 * t, duration=100 * 2 * np.pi / 2.0 + 1e-9,
                   n_transient=50, rtol=rtol)
    assert ds.sizes["mesh"] == 100
    y0 = np.array([ds["x"].values[0, 0], ds["v"].values[0, 0]])
    ref = np.asarray(iterate(m, y0, 99, start=50).y)
    got = np.stack([ds["x"].values[1:, 0], ds["v"].values[1:, 0]], 1)
    assert np.max(np.abs(got - ref)) < 1e-9  # measured: 1.1e-11 (rtol 1e-10), 8e-11 (1e-9)
    assert np.all(ds["Omega"].values == 2.0)
    tr = gj.simulate(m, y0, 3, samples_per_mesh=16, start=50)
    np.testing.assert_allclose(ds["x"].values[:3].ravel(), np.asarray(tr.x), atol=1e-9)
    assert ds["contact_loss"].values.max() > 0  # the N-2 region: contact is lost


def _ramp_mesh_reference(m, O0, rate, j, y):
    """Mesh j of the linear ramp Ω = O0 + rate τ from the state y at its start, by an
    integrator independent of the run-up's: time τ (not the phase) as the variable, the phase
    φ = O0 τ + rate τ²/2 in closed form, scipy's DOP853 at rtol 1e-12 region by region with
    every contact change a terminal event, and every extremum of u a terminal event too, at
    steps of at most 1/16 of the mesh (shorter than the gap between two extrema of u, so u is
    monotone between stops and no crossing hides inside a step). Returns the state at the
    mesh end and the entries into back-side contact."""
    from scipy.integrate import solve_ivp

    def harm(name, phase_name, p, deriv=False):
        c, ph = np.asarray(getattr(m, name), float), np.asarray(getattr(m, phase_name), float)
        n = np.arange(1, len(c) + 1)
        return float(-np.sum(n * c * np.sin(n * p + ph)) if deriv
                     else np.sum(c * np.cos(n * p + ph)))

    def phase(t):
        return O0 * t + 0.5 * rate * t * t

    def t_at(k):  # the time the phase reaches mesh k
        return (-O0 + math.sqrt(O0 * O0 + 4 * math.pi * rate * k)) / rate

    delta = float(m.mesh_error(j))

    def u(t, y):
        return y[0] - harm("e", "psi", phase(t)) - delta

    def du(t, y):
        return y[1] - harm("e", "psi", phase(t), deriv=True) * (O0 + rate * t)

    def rhs(t, y, R):
        fu = 0.0 if R == 0 else u(t, y) - R
        p = phase(t)
        return [y[1], float(m.Fm) + harm("f", "chi", p) - 2 * float(m.zeta) * y[1]
                - (1 + harm("kappa", "phi", p)) * fu]

    def event(fn, direction):
        fn.terminal, fn.direction = True, direction
        return fn

    t, t_end, y = t_at(j), t_at(j + 1), np.asarray(y, float)
    u0 = u(t, y)
    R, imp, xdir = (1 if u0 > 1 else -1 if u0 < -1 else 0), 0, -np.sign(du(t, y))
    while t < t_end:
        evs = [(event(lambda t, y: u(t, y) - 1.0, -1 if R == 1 else 1), 1.0)] if R >= 0 else []
        if R <= 0:
            evs.append((event(lambda t, y: u(t, y) + 1.0, 1 if R == -1 else -1), -1.0))
        evs.append((event(du, xdir), None))  # None: an extremum of u
        sol = solve_ivp(lambda t, y, R=R: rhs(t, y, R), (t, t_end), y, method="DOP853", rtol=1e-12,
                        atol=1e-14, events=[g for g, _ in evs], max_step=(t_end - t_at(j)) / 16)
        t, y = sol.t[-1], sol.y[:, -1]
        if sol.status != 1:
            continue
        i = min((k for k, te in enumerate(sol.t_events) if len(te)),
                key=lambda k: sol.t_events[k][0])
        t, y, lvl = sol.t_events[i][0], sol.y_events[i][0], evs[i][1]
        if lvl is None:
            xdir = -xdir  # past a maximum the next extremum is a minimum, and conversely
        else:
            R = (0 if R == 1 else 1) if lvl == 1.0 else (0 if R == -1 else -1)
            imp += int(R == -1)
            xdir = -np.sign(du(t, y))
    return y, imp


def test_run_up_mesh_by_mesh_against_an_event_located_solver():
    # a varying speed, all three contact regions and pitch errors: the chaos preset (back-side
    # impacts) with once-per-turn pinion deviations, Ω 1.2 -> 1.35 at dΩ/dτ = 1e-3 (30
    # meshes). Chaotic, so each mesh is checked from the run-up's own state at its start (an
    # error would otherwise grow by 10^5 over the run); before, with the steps over the
    # kinks, 7.6e-9 at the worst mesh and an impact counted in the next mesh (from samples)
    m = gj.presets.chaos().nondim()
    m = m.replace(delta_p=0.05 * np.sin(2 * np.pi * np.arange(m.Zp) / m.Zp))
    O0, rate = 1.2, 1e-3
    y0 = np.asarray(gj.iterate(m.replace(Omega=O0), np.array([float(m.Fm) + 1.0, 0.0]), 300,
                               last_only=True).y).reshape(-1)
    ds = gj.run_up(m, (O0, 1.35), rate, y0=y0)
    X = np.stack([ds["x"].values[:, 0], ds["v"].values[:, 0]], 1)
    refs = [_ramp_mesh_reference(m, O0, rate, j, X[j]) for j in range(ds.sizes["mesh"] - 1)]
    err = np.abs(np.array([r[0] for r in refs]) - X[1:]).max()
    assert err < 1e-10, err  # measured: 1.1e-11
    imp = ds["impacts"].values[:-1]
    np.testing.assert_array_equal(imp, [r[1] for r in refs])  # located: each entry once
    assert imp.sum() >= 5 and ds["contact_loss"].values.max() > 0


def test_a_zero_load_step_leaves_the_motion_unchanged():
    m = gj.presets.neighboring_p2().nondim().replace(Omega=1.6)
    same = gj.load_step(m, float(m.Fm), at_mesh=40, n_meshes=120)
    ref = gj.simulate(m, np.asarray(gj.iterate(m, np.array([float(m.Fm) + 1.0, 0.0]), 300,
                                               last_only=True).y).reshape(-1), 120,
                      samples_per_mesh=16, start=300)
    np.testing.assert_allclose(same["x"].values.ravel(), np.asarray(ref.x), rtol=0, atol=1e-12)
    up = gj.load_step(m, 2.0 * float(m.Fm), at_mesh=40, n_meshes=120)
    np.testing.assert_array_equal(up["x"].values[:40], same["x"].values[:40])
    assert np.mean(up["x"].values[-20:]) > np.mean(same["x"].values[-20:]) + 0.5 * float(m.Fm)


@pytest.mark.slow
def test_run_up_jump_moves_to_the_sweep_as_the_rate_goes_to_zero():
    # perfect_p2: the quasi-static run-up jumps from P-1 to P-2 at the doubling (Ω ≈ 1.89);
    # at a finite rate the state stays near the unstable P-1 for a while (slow passage), so
    # the jump comes later the faster the run, and its delay shrinks as sqrt(rate).
    # The delay is logarithmic in what seeds the alternating mode that grows past the
    # doubling. perfect_p2 has no pitch errors, so only rounding and the integrator's error
    # would seed it, and the jump would move with the step sequence (0.005 in Ω at 1e-4
    # between rtol 1e-10 and 1e-12, two windows). So the model gets a physical seed, stated:
    # the gear (26 teeth, an even count) cut with a 2-tooth indexing fault of ±1e-6 b
    # (±0.01 nm), so δ_k alternates by ±1e-6 from mesh to mesh, some 1e5 times the
    # integrator's error. The jump is then decided by the physics (measured: the same Ω to
    # 1e-14 at rtol 1e-10 and 1e-12, at every rate here)
    import json

    pair = gj.presets.perfect_p2()
    b = 0.5 * float(pair.backlash)
    m = pair.replace(delta_g=gj.pitch.grouped(26, [1e-6 * b, -1e-6 * b])).nondim()
    assert m.r == 2 and float(m.mesh_error(0)) == -float(m.mesh_error(1)) == pytest.approx(-1e-6)
    step = 0.02
    sw = gj.sweep(m, "Omega", np.arange(1.5, 2.2 + 1e-9, step), "up")  # the engine, exact
    j0 = json.loads(sw.attrs["jumps_up"])[0]
    rates = [3e-6, 1e-5, 3e-5, 1e-4]  # 68,701 to 2,061 meshes
    runs = [gj.run_up(m, (1.5, 2.2), r) for r in rates]
    jumps = [json.loads(ds.attrs["jumps"])[0] for ds in runs]
    assert all(a < b for a, b in zip(jumps, jumps[1:]))  # faster: further up, monotonically
    assert abs(jumps[0] - j0) <= step  # the slowest run jumps where the sweep does
    # extrapolated to rate 0 along the slow-passage law jump = J0 + c sqrt(rate) (the three
    # slowest runs, where the law holds): J0 within the sweep's spacing of its jump
    c, J0 = np.polyfit(np.sqrt(rates[:3]), jumps[:3], 1)
    assert c > 0 and abs(J0 - j0) <= step, (J0, j0)
    # the seed, not the step sequence, decides: at the fastest rate (the longest delay, the
    # most sensitive) another tolerance jumps within one window of the jump-finding rule
    # (measured: the same Ω to 1e-14; without the seed 0.005 apart, two windows)
    fast = runs[-1]
    window = fast.attrs["window_meshes"] * np.max(np.diff(fast["Omega"].values))
    j12 = json.loads(gj.run_up(m, (1.5, 2.2), rates[-1], rtol=1e-12).attrs["jumps"])[0]
    assert abs(j12 - jumps[-1]) <= window, (j12, jumps[-1], window)


@pytest.mark.parametrize("kw, msg", [
    (dict(omega=(1.5, 2.2), rate=0.0), "rate must be a positive number"),
    (dict(omega=(1.5, 2.2), rate=-1e-3), "rate must be a positive number"),
    (dict(omega=(1.5, 1.5), rate=1e-3), "omega must be two different positive"),
    (dict(omega=(1.5,), rate=1e-3), r"omega must be \(start, stop\)"),
    (dict(profile=lambda t: 1.6 - 0.01 * t, duration=200.0),
     "profile must give a finite, positive"),
    (dict(profile=lambda t: 1.6, duration=-1.0), "duration must be"),
])
def test_run_up_bad_input(kw, msg):
    with pytest.raises(ValueError, match=msg):
        gj.run_up(gj.presets.perfect_p2().nondim(), **kw)


def test_cli_runup_in_a_subprocess_exits_0(tmp_path):
    import subprocess
    import sys

    cmd = [sys.executable, "-c", "from gearjax._io.cli import run; run()", "runup",
           "--start", "1.8",
           "--stop", "2.0", "--rates", "1e-3", "--sweep-step", "0.05", "--out", str(tmp_path / "r")]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert ("rate 0.001 per tau^2" in p.stdout
            and (tmp_path / "r" / "runup.png").stat().st_size > 5000)
    ds = gj.load(tmp_path / "r" / "runup_0.npz")
    assert ds["Omega"].values[0] == pytest.approx(1.8) and ds["Omega"].values[-1] <= 2.0
    p = subprocess.run(cmd[:4] + ["--rates", "0", "--out", str(tmp_path / "bad")],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 2 and "rate must be a positive number" in p.stderr


def test_run_up_of_a_gear_pair_is_in_si_units():
    pair = gj.presets.perfect_p2()
    wn = float(pair.omega_n)
    si = gj.run_up(pair, (1.8 * wn, 1.9 * wn), 1e-3 * wn ** 2)  # rad/s and rad/s²
    nd = gj.run_up(pair.nondim(), (1.8, 1.9), 1e-3)
    np.testing.assert_array_equal(si["x"].values, nd["x"].values)
    np.testing.assert_allclose(si["omega_m"].values, nd["Omega"].values * wn, rtol=1e-12)
    np.testing.assert_allclose(si["t"].values, nd["tau"].values / wn, rtol=1e-12)
