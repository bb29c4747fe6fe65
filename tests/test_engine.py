"""The engine: accuracy against independent references, order, batching, derivatives."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import mesh_map_ref, params

import gearjax as gj
from gearjax._core import engine as _engine

SUB = gj.Solver(substeps=64)  # one static configuration for all random cases: one compile


def _random_models(n, seed):
    rng = np.random.default_rng(seed)
    models, ys, ks = [], [], []
    for _ in range(n):
        models.append(gj.Model(
            Zp=5, Zg=7, Omega=rng.uniform(0.1, 3.0), zeta=rng.uniform(0.0, 0.1),
            Fm=rng.uniform(0.0, 1.0), kappa=rng.uniform(0, 0.3, 2), phi=rng.uniform(-3, 3, 2),
            e=rng.uniform(0, 0.3, 1), psi=rng.uniform(-3, 3, 1), f=rng.uniform(0, 0.2, 1),
            chi=rng.uniform(-3, 3, 1), delta_p=rng.uniform(-0.5, 0.5, 5),
            delta_g=rng.uniform(-0.5, 0.5, 7)))
        ys.append([rng.uniform(-4, 4), rng.uniform(-2.5, 2.5)])
        ks.append(int(rng.integers(0, 35)))
    assert len({m.r for m in models}) == 1
    stacked = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *models)
    return models, stacked, np.array(ys), np.array(ks)


@pytest.fixture(scope="module")
def random_cases():
    return _random_models(40, seed=7)


def test_mesh_map_matches_event_located_dop853(random_cases):
    models, stacked, ys, ks = random_cases
    f = jax.jit(jax.vmap(lambda m, y, k: gj.mesh_map(m, y, k, solver=SUB)))
    got = np.asarray(f(stacked, jnp.asarray(ys), jnp.asarray(ks)))
    errs, visited, kinks = [], set(), 0
    for m, y, k, g in zip(models, ys, ks, got):
        ref, nk, vis = mesh_map_ref(params(m), y, int(k))
        errs.append(np.max(np.abs(ref - g)))
        visited |= vis
        kinks += nk
    assert visited == {-1, 0, 1}, "random cases must cover forward, lost and back-side contact"
    assert kinks > 40
    assert max(errs) <= 1e-8, f"max error {max(errs):.3g}"


def test_default_substeps_accuracy_seed():
    m = gj.presets.seed().nondim()
    rng = np.random.default_rng(3)
    for _ in range(6):
        y = rng.uniform([-2, -1], [4, 1])
        k = int(rng.integers(0, 546))
        ref, _, _ = mesh_map_ref(params(m), y, k)
        assert np.max(np.abs(np.asarray(gj.mesh_map(m, y, k)) - ref)) <= 1e-9


def test_linear_regime_closed_form():
    # always in forward contact, κ = 0, no errors: a damped oscillator about x = 1 + F
    zeta, F = 0.07, 0.4
    m = gj.Model(Zp=3, Zg=4, Omega=0.9, zeta=zeta, Fm=F, kappa=[0.0])
    y0 = np.array([1.0 + F + 0.3, -0.2])
    n = 3
    ys = np.asarray(gj.iterate(m, y0, n).y)
    wd = math.sqrt(1 - zeta**2)
    T = 2 * math.pi / 0.9
    for j in range(1, n + 1):
        t = j * T
        a, b = y0[0] - 1 - F, (y0[1] + zeta * y0[0] - zeta * (1 + F)) / wd
        x = 1 + F + math.exp(-zeta * t) * (a * math.cos(wd * t) + b * math.sin(wd * t))
        v = math.exp(-zeta * t) * (-zeta * (a * math.cos(wd * t) + b * math.sin(wd * t))
                                   + wd * (-a * math.sin(wd * t) + b * math.cos(wd * t)))
        np.testing.assert_allclose(ys[j - 1], [x, v], atol=1e-11)


def test_free_flight_closed_form():
    # lost contact for the whole mesh: x'' + 2ζx' = F, exactly solvable
    zeta, F = 0.05, 0.01
    m = gj.Model(Zp=3, Zg=4, Omega=1.3, zeta=zeta, Fm=F, kappa=[0.3])
    y0 = np.array([-0.5, 0.02])
    T = 2 * math.pi / 1.3
    res = gj.iterate(m, y0, 1)
    a = 2 * zeta
    v = F / a + (y0[1] - F / a) * math.exp(-a * T)
    x = y0[0] + F / a * T + (y0[1] - F / a) * (1 - math.exp(-a * T)) / a
    np.testing.assert_allclose(np.asarray(res.y[0]), [x, v], atol=1e-12)
    np.testing.assert_allclose(np.asarray(res.contact[0]), [0, 1, 0], atol=1e-12)


def test_convergence_order_smooth_case():
    # Hill's equation (always in contact): error against a tight reference vs substep length
    m = gj.Model(Zp=3, Zg=4, Omega=0.25, zeta=0.05, Fm=3.0, kappa=[0.25, 0.1], phi=[0.3, 1.0])
    y0 = np.array([4.0, 0.0])
    ref, nk, vis = mesh_map_ref(params(m), y0, 0)
    assert nk == 0 and vis == {1}
    subs = [3, 4, 6, 8]
    errs = [float(np.max(np.abs(np.asarray(gj.mesh_map(m, y0, 0, solver=gj.Solver(substeps=s)))
                                - ref))) for s in subs]
    assert errs[-1] > 1e-13, errs  # still above round-off
    slope = -np.polyfit(np.log(subs), np.log(errs), 1)[0]
    # degree-12 collocation: local error O(h^14), global O(h^13); demand at least 11
    assert slope > 11, (slope, errs)


def test_vmap_shapes():
    m = gj.presets.seed().nondim()
    ys = jnp.zeros((5, 2)).at[:, 0].set(jnp.linspace(0, 2, 5))
    out = jax.vmap(lambda y: gj.iterate(m, y, 7))(ys)
    assert out.y.shape == (5, 7, 2) and out.status.shape == (5,)
    assert out.contact.shape == (5, 7, 3) and out.impacts.shape == (5, 7)
    np.testing.assert_allclose(np.asarray(out.contact.sum(-1)), 1.0, atol=1e-12)
    last = jax.vmap(lambda y: gj.iterate(m, y, 7, last_only=True))(ys)
    assert last.y.shape == (5, 2)
    np.testing.assert_allclose(np.asarray(last.y), np.asarray(out.y[:, -1]), atol=1e-14)
    oms = jnp.array([0.8, 1.0, 1.2])
    solver = gj.Solver(substeps=8)
    over_models = jax.vmap(
        lambda om: gj.mesh_map(eqx.tree_at(lambda mm: mm.Omega, m, om), ys[1], solver=solver))(oms)
    assert over_models.shape == (3, 2)
    both = jax.vmap(lambda om: jax.vmap(
        lambda y: gj.mesh_map(eqx.tree_at(lambda mm: mm.Omega, m, om), y, solver=solver))(ys))(oms)
    assert both.shape == (3, 5, 2)
    np.testing.assert_allclose(np.asarray(both[:, 1]), np.asarray(over_models), atol=1e-14)
    one = gj.mesh_map(m.replace(Omega=1.2), ys[3], solver=solver)
    np.testing.assert_allclose(np.asarray(both[2, 3]), np.asarray(one), atol=1e-13)


def test_macro_map_and_simulate_agree_with_iterate():
    m = gj.Model(Zp=3, Zg=2, Omega=1.1, Fm=0.5, delta_p=[0.1, -0.1, 0.0], delta_g=[0.05, -0.05])
    assert m.r == 6
    y0 = jnp.array([1.2, 0.1])
    it = gj.iterate(m, y0, 12)
    np.testing.assert_allclose(np.asarray(gj.macro_map(m, y0, 2)), np.asarray(it.y[-1]), atol=1e-13)
    tr = gj.simulate(m, y0, 12, samples_per_mesh=16)
    starts = np.stack([np.asarray(tr.x), np.asarray(tr.v)], 1)[16::16]
    np.testing.assert_allclose(starts, np.asarray(it.y[:-1]), atol=1e-12)
    assert tr.tau.shape == (12 * 16,)
    # contact state per sample agrees with u = x − e − δ_k
    delta = np.asarray(gj.mesh_errors(m.delta_p, m.delta_g, 12))[np.asarray(tr.mesh)]
    u = np.asarray(tr.x) - delta
    c = np.asarray(tr.contact)
    clear = np.abs(np.abs(u) - 1) > 1e-9
    np.testing.assert_array_equal(c[clear], np.where(u > 1, 1, np.where(u < -1, -1, 0))[clear])


def _fd(f, x, h):
    return (f(x + h) - f(x - h)) / (2 * h)


def test_jvp_wrt_state_exact_switch():
    m = gj.presets.seed().nondim()
    y0 = jnp.array([1.3, 0.4])
    f = lambda y: gj.iterate(m, y, 6, last_only=True).y  # noqa: E731
    res = gj.iterate(m, y0, 6)
    assert int(res.impacts.sum()) > 0  # the derivative crosses kinks
    for d in (jnp.array([1.0, 0.0]), jnp.array([0.0, 1.0])):
        _, tang = jax.jvp(f, (y0,), (d,))
        fd = _fd(lambda s: np.asarray(f(y0 + s * d)), 0.0, 1e-5)
        np.testing.assert_allclose(np.asarray(tang), fd, rtol=1e-5, atol=1e-8)


def test_grad_wrt_parameters_smooth_switch():
    m0 = gj.Model(Zp=3, Zg=2, Omega=1.1, zeta=0.05, Fm=0.5, kappa=[0.2], phi=[0.3],
                  delta_p=[0.1, -0.1, 0.0], delta_g=[0.05, -0.05])
    solver = gj.Solver(switch="smooth", smooth_width=0.1, smooth_steps=64)
    y0 = jnp.array([1.2, 0.1])

    def loss(m):
        ys = gj.iterate(m, y0, 6, solver=solver).y
        return jnp.sum(ys[:, 0] ** 2) + jnp.sum(ys[:, 1])

    g = jax.jit(jax.grad(loss))(m0)
    checks = [("kappa", 0), ("phi", 0), ("delta_p", 1), ("delta_g", 0)]
    for name, i in checks:
        def f(s, name=name, i=i):
            arr = getattr(m0, name)
            mm = eqx.tree_at(lambda q: getattr(q, name), m0, arr.at[i].add(s))
            return float(loss(mm))
        fd = _fd(f, 0.0, 1e-5)
        assert float(getattr(g, name)[i]) == pytest.approx(fd, rel=1e-5, abs=1e-8), name
    fz = lambda s: float(loss(eqx.tree_at(lambda q: q.zeta, m0, m0.zeta + s)))  # noqa: E731
    assert float(g.zeta) == pytest.approx(_fd(fz, 0.0, 1e-5), rel=1e-5)


def test_smooth_switch_close_to_its_own_reference():
    m = gj.presets.seed().nondim()
    solver = gj.Solver(switch="smooth", smooth_width=0.05, smooth_steps=256)
    y0 = np.array([1.5, -0.3])
    ref, _, _ = mesh_map_ref(params(m), y0, 3, smooth_width=0.05)
    got = np.asarray(gj.mesh_map(m, y0, 3, solver=solver))
    np.testing.assert_allclose(got, ref, atol=1e-7)
    # and the smoothed solution is near the exact one: |f_ε − f| ≤ ε ln 2
    exact = np.asarray(gj.mesh_map(m, y0, 3))
    assert np.max(np.abs(exact - got)) < 0.05


def test_no_retrace_with_new_parameter_values():
    m = gj.presets.seed().nondim()
    y0 = jnp.array([1.0, 0.0])
    gj.iterate(m, y0, 5)
    before = _engine._TRACES["iterate"]
    for kap, z, om in ((0.25, 0.04, 1.05), (0.15, 0.06, 0.95)):
        m2 = eqx.tree_at(lambda q: (q.kappa, q.zeta, q.Omega), m,
                         (jnp.array([kap]), jnp.asarray(z), jnp.asarray(om)))
        gj.iterate(m2, jnp.array([0.5, 0.1]), 5, start=17)
    assert _engine._TRACES["iterate"] == before


def test_failed_trajectory_does_not_poison_batch():
    m = gj.presets.seed().nondim()
    solver = gj.Solver(bound=50.0)
    ys = jnp.array([[1.0, 0.0], [80.0, 0.0], [jnp.nan, 0.0], [0.5, 0.2]])
    out = jax.vmap(lambda y: gj.iterate(m, y, 4, solver=solver))(ys)
    assert out.status.tolist() == [0, 1, 2, 0]
    assert np.all(np.isnan(np.asarray(out.y[1:3])))
    for i in (0, 3):
        alone = gj.iterate(m, ys[i], 4, solver=solver)
        np.testing.assert_array_equal(np.asarray(out.y[i]), np.asarray(alone.y))


def test_bad_arguments():
    m = gj.presets.seed().nondim()
    with pytest.raises(ValueError, match="n"):
        gj.iterate(m, jnp.zeros(2), 0)
    with pytest.raises(ValueError, match="y0"):
        gj.iterate(m, jnp.zeros(3), 2)
    with pytest.raises(ValueError, match="switch"):
        gj.Solver(switch="fuzzy")
    with pytest.raises(TypeError, match="GearPair"):
        gj.iterate(gj.presets.seed(), jnp.zeros(2), 2)


def test_batched_states_equal_vmap():
    m = gj.presets.seed().nondim()
    rng = np.random.default_rng(5)
    ys = jnp.asarray(np.stack([rng.uniform(-2, 4, 40), rng.uniform(-1.5, 1.5, 40)], 1))
    ys = ys.at[3].set(jnp.array([jnp.nan, 0.0]))
    batched = gj.iterate(m, ys, 12)
    mapped = jax.vmap(lambda y: gj.iterate(m, y, 12))(ys)
    assert batched.y.shape == (40, 12, 2) and batched.status.shape == (40,)
    assert int(batched.status[3]) == 2 and int(jnp.sum(batched.status != 0)) == 1
    for a, b in zip(batched, mapped):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(batched.impacts.sum()) > 20  # the batch really exercises the kink passes


def test_bernstein_hull_matrix_reproduces_polynomials():
    # sum_j b_j C(n, j) s^j (1 - s)^(n - j) with s = (t + 1)/2 must equal the polynomial itself
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, _engine._D))
    b = a @ _engine._BERN.T
    n = _engine._DEG
    t = np.linspace(-1, 1, 37)
    s = (t + 1) / 2
    basis = np.stack([math.comb(n, j) * s ** j * (1 - s) ** (n - j) for j in range(n + 1)])
    np.testing.assert_allclose(b @ basis, np.polynomial.polynomial.polyval(t, a.T), atol=1e-10)
    # so the coefficients bound the polynomial: the test that a substep holds no kink is exact
    vals = np.polynomial.polynomial.polyval(t, a.T)
    assert np.all(vals >= b.min(1, keepdims=True) - 1e-12)
    assert np.all(vals <= b.max(1, keepdims=True) + 1e-12)


def test_auto_substeps_inside_outer_jit():
    import warnings

    m = gj.presets.seed().nondim()
    y0 = jnp.array([2.0, 0.1])
    eager = gj.iterate(m, y0, 3).y
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a concrete, closed-over model: no fallback warning
        jitted = jax.jit(lambda y: gj.iterate(m, y, 3).y)(y0)
    # constants folded at compile time round differently, hence not bit for bit
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(eager), rtol=0, atol=1e-13)
    assert gj.auto_substeps(m) == 8
    with pytest.warns(UserWarning, match="traced"):
        jax.jit(lambda mm, y: gj.iterate(mm, y, 1).y)(m, y0)


def test_a_shallow_contact_episode_is_one_impact():
    # Next to the grazing of the perfect pair's P-2 isola (Ω ≈ 1.7279085, docs/continuation.md)
    # a contact episode appears at τ ≈ 2.04 on the free flight, as shallow as one likes.
    # The engine counted 3 to 9 impacts over the period for it (the crossing just made found
    # again at rounding level; Newton's root next to a tangency left unconverged), and
    # flagged some states "too many kinks". Its depth D = max u − 1 of the free flight
    # x'' = F̄ − 2ζx' in closed form, set by the state: D moves with x̄0 one for one.
    from reference_impacts import impacts_ref

    z = np.zeros
    Om, zeta, Fm, e1 = 1.7279085 + 1e-5, 0.05, 0.1, 0.1
    m = gj.Model(Zp=21, Zg=26, Omega=Om, zeta=zeta, Fm=Fm, kappa=(0.2,), e=(e1,),
                 delta_p=z(21), delta_g=z(26))
    y_orb = np.array([0.98271433, -0.14635304])  # near the P-2 orbit at this Ω
    c = 2 * zeta
    s = np.linspace(1.9, 2.2, 300001)

    def depth(y):
        x = y[0] + Fm / c * s + (y[1] - Fm / c) * (1 - np.exp(-c * s)) / c
        return np.max(x - e1 * np.cos(Om * s)) - 1.0

    Ds = [sign * 10.0 ** -k for k in (4, 7, 10, 12) for sign in (1, -1)]
    Y = np.array([y_orb + [D - depth(y_orb), 0.0] for D in Ds])
    batch = gj.iterate(m, jnp.asarray(Y), 2)
    for y, D, imp_b in zip(Y, Ds, np.asarray(batch.impacts)):
        assert depth(y) == pytest.approx(D, abs=1e-13)  # (the grid resolves the peak)
        one = gj.iterate(m, y, 2)
        imp_ref, y_ref, _ = impacts_ref(m, y, 2)
        assert int(one.status) == 0
        # one entry for the episode (D > 0), one at τ ≈ 3.50, none in the second mesh
        assert list(imp_b) == list(np.asarray(one.impacts)) == list(imp_ref) == [1 + (D > 0), 0]
        np.testing.assert_allclose(np.asarray(one.y[-1]), y_ref, rtol=0, atol=1e-10)
