"""Property-based tests (hypothesis) of the model's invariants, and determinism (issue 14).

The invariants hold for every model, not just the presets:
- the Lyapunov exponents sum to −2ζ per unit τ (the trace of the field's Jacobian is −2ζ
  everywhere, kinks included: Liouville), so the multipliers of n meshes multiply to
  exp(−2ζ n T) — at any state, periodic or not;
- the combination period r divides lcm(Z_p, Z_g), and δ_{k+r} = δ_k;
- a batch gives the results of one state at a time (vmap of the single-state call, bit for
  bit);
- a saved result reads back equal, in both file formats.
Shapes are fixed (8 states, 16 substeps) so the examples share compiled programs."""

import math

import jax
import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gearjax as gj

SOLVER = gj.Solver(substeps=16)
SET = settings(max_examples=8, deadline=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture])

models = st.builds(
    lambda Om, z, Fm, k1, phi, e1: gj.Model(Omega=Om, zeta=z, Fm=Fm, kappa=(k1,), phi=(phi,),
                                            e=(e1,)),
    st.floats(1.2, 2.4), st.floats(0.01, 0.12), st.floats(0.05, 0.6), st.floats(0.0, 0.4),
    st.floats(-math.pi, math.pi), st.floats(0.0, 0.3))
states = st.lists(st.tuples(st.floats(-2.0, 4.0), st.floats(-2.0, 2.0)), min_size=8, max_size=8)


@SET
@given(m=models, ys=states)
def test_lyapunov_exponents_sum_to_minus_two_zeta(m, ys):
    L = gj.lyapunov_spectrum(m, np.array(ys), 40, transient=0, n_segments=4, solver=SOLVER)
    ok = np.asarray(L.status) == 0
    assert ok.all()
    np.testing.assert_allclose(L.exponents.sum(axis=1), -2 * float(m.zeta), rtol=0, atol=1e-9)


@SET
@given(m=models, ys=states, n=st.integers(1, 3))
def test_multipliers_multiply_to_exp_minus_two_zeta_n_T(m, ys, n):
    orbit = gj.PeriodicOrbit(y=np.array(ys), n=n, steps=n, start=0, residual=np.zeros(8),
                             converged=np.ones(8, bool), iterations=np.zeros(8, int))
    F = gj.floquet(m, orbit, solver=SOLVER)
    prod = np.prod(F.multipliers, axis=1)
    want = math.exp(-2 * float(m.zeta) * n * float(m.T))
    np.testing.assert_allclose(prod.real, want, rtol=1e-9)
    np.testing.assert_allclose(prod.imag, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(F.monodromy), want, rtol=1e-9)


@settings(max_examples=40, deadline=None)
@given(Zp=st.integers(3, 40), Zg=st.integers(3, 40), data=st.data())
def test_combination_period_divides_lcm_and_repeats(Zp, Zg, data):
    # (gj.mesh_errors is checked against the same formula in test_mesh_errors_are_the_formula)
    def pick(Z):  # at most one value per tooth (a draw longer than Z does not fit)
        return st.lists(st.sampled_from([0.0, 0.1, -0.05, 0.2]), min_size=1, max_size=min(4, Z))

    dp = np.zeros(Zp)
    dg = np.zeros(Zg)
    vals_p = data.draw(pick(Zp))
    vals_g = data.draw(pick(Zg))
    dp[: len(vals_p)] = vals_p
    dg[: len(vals_g)] = vals_g
    r = gj.combination_period(dp, dg)
    lcm = Zp * Zg // math.gcd(Zp, Zg)
    assert lcm % r == 0
    k = np.arange(2 * lcm + r)  # δ_k from MODEL.md §1 directly (numpy, not gj.mesh_errors)
    d = dp[k % Zp] - dg[k % Zg]
    np.testing.assert_array_equal(d[r:], d[:-r])
    # and no smaller period works
    for q in range(1, r):
        if r % q == 0:
            assert not np.array_equal(d[q:], d[:-q])


@SET
@given(m=models, ys=states)
def test_a_batch_gives_the_one_state_results(m, ys):
    y = np.array(ys)
    batch = gj.iterate(m, y, 12, solver=SOLVER)
    one = jax.vmap(lambda yy: gj.iterate(m, yy, 12, solver=SOLVER).y)(y)
    np.testing.assert_array_equal(np.asarray(batch.y), np.asarray(one))
    for i in (0, 5):  # and a plain single-state call: the same numbers to rounding
        np.testing.assert_allclose(np.asarray(gj.iterate(m, y[i], 12, solver=SOLVER).y),
                                   np.asarray(batch.y)[i], rtol=0, atol=1e-12)


floats = st.floats(allow_nan=True, allow_infinity=False, width=64)
words = st.text(alphabet=st.characters(codec="ascii", categories=("L", "N")), min_size=0,
                max_size=6)


@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(x=st.lists(floats, min_size=1, max_size=6), labels=st.lists(words, min_size=1, max_size=6),
       n=st.integers(-5, 5), note=words)
def test_save_load_round_trip_both_formats(x, labels, n, note, tmp_path_factory):
    ds = xr.Dataset({"x": (("p",), np.array(x)), "label": (("q",), np.array(labels, dtype=object)),
                     "count": (("p",), np.full(len(x), n, np.int32))},
                    coords={"p": np.arange(len(x), dtype=float)},
                    attrs={"kind": "test", "note": note, "complete": 1, "r": float(n)})
    d = tmp_path_factory.mktemp("rt")
    for name in ("r.npz", "r.nc"):
        back = gj.load(gj.save(ds, d / name))
        np.testing.assert_array_equal(back["x"].values, ds["x"].values)
        assert list(back["label"].values.astype(str)) == [str(s) for s in labels]
        np.testing.assert_array_equal(back["count"].values, ds["count"].values)
        assert back.attrs == ds.attrs


def test_the_same_call_twice_gives_the_same_bits():
    m = gj.presets.perfect_p2().nondim()
    ics = np.array([[1.5, 0.0], [3.0, -0.5], [0.2, 1.0], [2.0, 0.3]])
    a = gj.bifurcation(m, "Omega", [1.7, 2.0], ics=ics, n_transient=60, n_keep=16)
    b = gj.bifurcation(m, "Omega", [1.7, 2.0], ics=ics, n_transient=60, n_keep=16)
    for name in a.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
    L1 = gj.lyapunov_spectrum(m, ics, 64, transient=0, n_segments=4)
    L2 = gj.lyapunov_spectrum(m, ics, 64, transient=0, n_segments=4)
    np.testing.assert_array_equal(L1.exponents, L2.exponents)


if __name__ == "__main__":  # pragma: no cover
    pytest.main([__file__, "-q"])


def test_mesh_errors_are_the_formula():
    rng = np.random.default_rng(0)
    for Zp, Zg, start in ((5, 7, 0), (21, 26, 3)):
        dp, dg = rng.normal(size=Zp), rng.normal(size=Zg)
        k = np.arange(start, start + 3 * Zp * Zg)
        np.testing.assert_array_equal(np.asarray(gj.mesh_errors(dp, dg, len(k), start)),
                                      dp[k % Zp] - dg[k % Zg])
