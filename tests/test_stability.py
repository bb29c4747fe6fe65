"""Stability (issue 5): Lyapunov spectra, shooting, Floquet multipliers, the generic entry.

References that do not come from the code: Liouville's formula (the Jacobian's trace is
−2ζ everywhere), closed forms of the damped linear oscillator, an independent scipy
integration of the variational equation, a published Lyapunov spectrum (Ueda's
oscillator), and the independent event-located reference solver.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import mesh_map_ref, params
from scipy.integrate import solve_ivp

import gearjax as gj
from gearjax._analyses import stability as _stability

ICS = jnp.array([[1.5, 0.0], [3.0, 0.0], [0.0, 0.0], [-1.0, 1.0]])


def _linear(kappa=(), Fm=5.0, zeta=0.05, Omega=0.7, delta=0.0):
    """Always in forward contact (load far above the backlash): a linear (Hill) oscillator."""
    return gj.Model(Zp=3, Zg=5, Omega=Omega, zeta=zeta, Fm=Fm, kappa=kappa, e=(0.3,),
                    psi=(0.0,), delta_p=np.array([0.0, delta, -delta]), delta_g=np.zeros(5))


def test_exponents_sum_to_minus_two_zeta_periodic_and_chaotic():
    for preset in ("perfect_p2", "chaos"):
        m = gj.presets.get(preset).nondim()
        L = gj.lyapunov_spectrum(m, ICS[:2], 200, transient=100)
        assert np.all(L.status == 0)
        total = L.exponents.sum(axis=1)
        # the sum is exact (Liouville) — far inside the reported error of each exponent
        assert np.all(np.abs(total + 2 * float(m.zeta)) < 1e-10)
        assert np.all(np.abs(total + 2 * float(m.zeta)) <= L.error.sum(axis=1) + 1e-10)
    # per iteration: the same numbers times the mesh period
    Li = gj.lyapunov_spectrum(m, ICS[:2], 200, transient=100, per="iteration")
    np.testing.assert_allclose(Li.exponents, L.exponents * float(m.T), rtol=1e-12)


def test_chaotic_preset_positive_periodic_negative():
    L = gj.largest_lyapunov(gj.presets.chaos().nondim(), ICS[:2], 600, transient=300)
    assert np.all(L.largest > 5 * L.error[:, 0]) and np.all(L.largest > 0.05)
    P = gj.largest_lyapunov(gj.presets.perfect_p2().nondim(), ICS[:2], 600, transient=300)
    assert np.all(P.largest < -5 * P.error[:, 0])
    # the running estimate settles: its last two segment values agree within a few errors
    assert np.all(np.abs(L.running[:, -1, 0] - L.running[:, -2, 0]) < 0.02)


def test_linear_regime_exponents_and_multipliers_closed_form():
    m = _linear()
    z, T = float(m.zeta), float(m.T)
    L = gj.lyapunov_spectrum(m, ICS[1], 400, transient=50)
    # both exponents −ζ (a complex pair of multipliers of equal modulus e^{−ζT})
    np.testing.assert_allclose(L.exponents, [-z, -z], atol=max(5 * L.error.max(), 2e-3))
    orb = gj.find_periodic_orbit(m, ICS[1], 1)
    assert orb.converged and orb.residual < 1e-12
    F = gj.floquet(m, orb)
    wd = np.sqrt(1 - z**2)
    exact = np.exp((-z + 1j * wd) * T), np.exp((-z - 1j * wd) * T)
    got = sorted(F.multipliers, key=lambda c: c.imag)
    np.testing.assert_allclose(got, sorted(exact, key=lambda c: c.imag), rtol=1e-10)
    assert F.stable and F.kind == "" and F.unstable == 0
    # the P-1 orbit is the closed-form steady state of x'' + 2ζx' + x = F + 1 + e cos Ωτ
    Om, e, Fm = float(m.Omega), 0.3, float(m.Fm)
    H = e / (1 - Om**2 + 2j * z * Om)
    np.testing.assert_allclose(orb.y, [Fm + 1 + H.real, -Om * H.imag], atol=1e-10)


def test_hill_multipliers_against_scipy_monodromy_and_liouville():
    m = _linear(kappa=(0.3, 0.1))
    orb = gj.find_periodic_orbit(m, ICS[1], 1)
    F = gj.floquet(m, orb)
    z, Om, T = float(m.zeta), float(m.Omega), float(m.T)
    kap, phi = np.asarray(m.kappa), np.asarray(m.phi)

    def var(t, Y):  # variational equation in contact: x'' + 2ζx' + k(t) x = 0, two columns
        k = 1 + sum(kap[n] * np.cos((n + 1) * Om * t + phi[n]) for n in range(len(kap)))
        X = Y.reshape(2, 2)
        return np.stack([X[1], -2 * z * X[1] - k * X[0]]).reshape(-1)

    sol = solve_ivp(var, (0, T), np.eye(2).reshape(-1), method="DOP853", rtol=1e-13, atol=1e-14)
    mono = sol.y[:, -1].reshape(2, 2)
    np.testing.assert_allclose(F.monodromy, mono, atol=1e-10)
    ref = np.sort_complex(np.linalg.eigvals(mono))
    np.testing.assert_allclose(np.sort_complex(F.multipliers), ref, atol=1e-10)
    # Liouville on a macro orbit with impacts: the product of the multipliers of the
    # period-2 orbit of the N-2 preset (2 r = 42 meshes) is exp(−2ζ · 42 T)
    mp = gj.presets.neighboring_p2().nondim()
    mo = gj.classify(mp, ICS[0], lyapunov=False)
    orb = gj.find_periodic_orbit(mp, mo.macro_points()[0], 2, start=mo.first + int(
        np.nonzero((mo.first + np.arange(mo.points.shape[0])) % mp.r == 0)[0][0]))
    assert orb.converged and orb.steps == 42
    Fp = gj.floquet(mp, orb)
    expect = np.exp(-2 * float(mp.zeta) * 42 * float(mp.T))
    # det M from the eigenvalues cancels: its rounding error is about eps·‖M‖², which at
    # |det M| ≈ 2e-6 is 1e-10 relative; allow that (and no more) besides rtol 1e-10
    norm2 = float(np.linalg.norm(Fp.monodromy)) ** 2
    np.testing.assert_allclose(np.prod(Fp.multipliers).real, expect, rtol=1e-10,
                               atol=1e-15 * max(norm2, 1.0))
    assert Fp.stable


def test_shooting_finds_the_simulated_orbit_and_an_unstable_one():
    m = gj.presets.perfect_p2().nondim()
    mo = gj.classify(m, ICS[0], lyapunov=False)
    target = mo.points[0]  # the P-2 point long simulation reaches (at an even mesh index)
    assert mo.first % 2 == 0
    guess = target + np.array([0.05, -0.03])
    orb = gj.find_periodic_orbit(m, guess, 2)
    assert orb.converged
    np.testing.assert_allclose(orb.y, target, atol=1e-9)
    assert gj.floquet(m, orb).stable
    # from the point (1.5, 0): an unstable period-1 orbit (a fixed point of the period-2 map
    # too), confirmed by the independent solver
    un = gj.find_periodic_orbit(m, np.array([1.5, 0.0]), 2)
    assert un.converged
    Fu = gj.floquet(m, un)
    assert not Fu.stable and Fu.unstable == 1
    P = params(m)
    y1, _, _ = mesh_map_ref(P, np.asarray(un.y), 0)
    y2, _, _ = mesh_map_ref(P, y1, 1)
    assert np.max(np.abs(y2 - un.y)) < 1e-8
    assert np.max(np.abs(un.y - target)) > 0.1 and np.max(np.abs(un.y - mo.points[1])) > 0.1
    # a batch of guesses is solved together, each to its own orbit
    both = gj.find_periodic_orbit(m, np.stack([guess, [1.5, 0.0]]), 2)
    np.testing.assert_allclose(both.y[0], orb.y, atol=1e-9)
    np.testing.assert_allclose(both.y[1], un.y, atol=1e-9)


def test_floquet_kind_names():
    k = _stability._kind
    assert k(np.array([0.999 + 0j, 0.2]), 0.02) == "fold"
    assert k(np.array([-1.005 + 0j, 0.1]), 0.02) == "period-doubling"
    assert k(np.array([0.6 + 0.8j, 0.6 - 0.8j]), 0.02) == "Neimark-Sacker"
    assert k(np.array([0.5 + 0j, 0.1]), 0.02) == ""


# ------------------------------------------------------------------ the generic entry
def _gear_as_forced_system(m, switches=True):
    def field(t, y, a):
        u = y[0] - m.te(t) - 0.0
        return jnp.stack([y[1], m.force(t) - 2 * m.zeta * y[1]
                          - m.stiffness(t) * (u - jnp.clip(u, -1.0, 1.0))])

    sw = ((lambda t, y, a: y[0] - m.te(t) - 1.0), (lambda t, y, a: y[0] - m.te(t) + 1.0))
    return gj.ForcedSystem(field, m.T, None, switches=sw if switches else (), name="gear")


@pytest.mark.slow  # heavy (about 40 s); run with -m slow
def test_forced_system_with_switches_equals_the_engine():
    m = gj.presets.chaos().nondim()  # r = 1: the period map is the micro map
    fs = _gear_as_forced_system(m)
    ys = jnp.array([[1.2, 0.3], [3.0, 0.0]])
    sec = gj.poincare(fs, ys, 2, 3)
    ref = gj.poincare(m, ys, 2, 3)
    assert np.max(np.abs(sec.points - ref.points)) < 1e-8
    # Jacobians through the event-located solve and through the exact engine agree
    J1 = jax.jacfwd(lambda y: gj._systems.base.as_system(fs).block(y[None], 0, 2)[0][0])(ys[0])
    J2 = jax.jacfwd(lambda y: gj.iterate(m, y, 2, last_only=True).y)(ys[0])
    np.testing.assert_allclose(np.asarray(J1), np.asarray(J2), rtol=0, atol=1e-7)


def test_published_exponents_of_ueda_oscillator():
    # x'' + k x' + x^3 = B cos t, k = 0.05, B = 7.5 (Ueda 1979). Lyapunov exponents
    # 0.0999 and −0.1499 per unit time (J. C. Sprott, Chaos and Time-Series Analysis,
    # OUP 2001; the zero exponent of the autonomous 3-D form drops out here).
    def ueda(t, y, a):
        return jnp.stack([y[1], -a["k"] * y[1] - y[0] ** 3 + a["B"] * jnp.cos(t)])

    fs = gj.ForcedSystem(ueda, 2 * np.pi, {"k": 0.05, "B": 7.5}, rtol=1e-9, atol=1e-11, name="Ueda")
    L = gj.lyapunov_spectrum(fs, jnp.array([[2.5, 0.0], [1.0, 0.5]]), 400, transient=50,
                             n_segments=8)
    assert np.all(L.status == 0)
    lam1 = L.exponents[:, 0]
    err = L.error[:, 0]
    assert np.all(np.abs(lam1 - 0.0999) < np.maximum(4 * err, 0.01))
    np.testing.assert_allclose(L.exponents.sum(axis=1), -0.05, atol=1e-6)
    # and sections / classify run on it
    mo = gj.classify(fs, jnp.array([2.5, 0.0]), n_transient=20, n_keep=40, lyapunov=False)
    assert mo.label == "aperiodic" and mo.r == 1


def test_bad_arguments_name_the_field():
    m = gj.presets.perfect_p2().nondim()
    with pytest.raises(ValueError, match="renormalise_every"):
        gj.lyapunov_spectrum(m, ICS[0], 100, renormalise_every=7)
    with pytest.raises(ValueError, match="per"):
        gj.lyapunov_spectrum(m, ICS[0], 100, per="mesh")
    with pytest.raises(ValueError, match="n_exponents"):
        gj.lyapunov_spectrum(m, ICS[0], 100, n_exponents=3)
    with pytest.raises(ValueError, match="period"):
        gj.ForcedSystem(lambda t, y, a: y, -1.0)
    with pytest.raises(TypeError, match="system"):
        gj.find_periodic_orbit("gear", ICS[0])
    with pytest.raises(ValueError, match="n must"):
        gj.find_periodic_orbit(m, ICS[0], 0)
