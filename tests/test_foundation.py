"""Foundation: the SI gear pair, the nondimensional model, pitch patterns, combination period."""

import math

import numpy as np
import pytest

import gearjax as gj


def test_seed_defaults_and_r():
    g = gj.presets.seed()
    assert (g.Zp, g.Zg) == (21, 26)
    assert g.m_eq == 1.0 and g.k0 == 1e8 and g.zeta == 0.05
    assert g.backlash == pytest.approx(20e-6) and g.Fm == 300.0
    assert g.stiffness_harmonics.tolist() == [0.2]
    assert np.max(np.abs(g.delta_p)) == pytest.approx(9e-6, rel=1e-2)
    assert np.max(np.abs(g.delta_g)) == pytest.approx(10e-6, rel=1e-2)
    assert g.r == 546 == math.lcm(21, 26)
    assert gj.combination_period(g.delta_p, g.delta_g) == 546
    m = g.nondim()
    assert m.r == 546
    assert float(m.Omega) == pytest.approx(1.0)
    assert float(m.Fm) == pytest.approx(300.0 / (1e8 * 10e-6))


@pytest.mark.parametrize("P,G", [(3, 2), (7, 13), (1, 26), (21, 2), (3, 13)])
def test_r_grouped_is_lcm(P, G):
    rng = np.random.default_rng(P * 100 + G)
    dp = gj.pitch.grouped(21, rng.normal(size=P))
    dg = gj.pitch.grouped(26, rng.normal(size=G))
    expected = math.lcm(P, G) if P > 1 or G > 1 else 1
    if P == 1:  # a constant pinion pattern only shifts every δ_k: r = G
        expected = G
    assert gj.combination_period(dp, dg) == expected


def test_r_zero_and_damaged_tooth():
    assert gj.combination_period(gj.pitch.zero(21), gj.pitch.zero(26)) == 1
    # constant deviations shift every δ_k equally: still r = 1
    assert gj.combination_period(np.full(21, 3e-6), np.full(26, 1e-6)) == 1
    dmg = gj.pitch.damaged_tooth(21, 4, 5e-6)
    assert gj.combination_period(dmg, gj.pitch.zero(26)) == 21
    assert gj.combination_period(gj.pitch.zero(21), gj.pitch.damaged_tooth(26, 0, 1e-6)) == 26
    assert gj.combination_period(dmg, gj.pitch.damaged_tooth(26, 3, 2e-6)) == 546


def test_r_independent_of_omega():
    g = gj.presets.seed()
    assert {g.replace(omega_m=w).nondim().r for w in (500.0, 3000.0, 2.6e4)} == {546}


def test_mesh_errors():
    dp = np.arange(3.0)
    dg = 10 * np.arange(2.0)
    d = np.asarray(gj.mesh_errors(dp, dg, 7))
    k = np.arange(7)
    np.testing.assert_array_equal(d, dp[k % 3] - dg[k % 2])
    np.testing.assert_array_equal(np.asarray(gj.mesh_errors(dp, dg, 3, start=4)), d[4:7])


def test_patterns():
    s = gj.pitch.sinusoid(21, 9e-6)
    np.testing.assert_allclose(s, 9e-6 * np.sin(2 * np.pi * np.arange(21) / 21))
    r1 = gj.pitch.random(26, 2e-6, seed=3)
    np.testing.assert_array_equal(r1, gj.pitch.random(26, 2e-6, seed=3))
    assert np.sqrt(np.mean(r1**2)) == pytest.approx(2e-6) and abs(r1.mean()) < 1e-18
    assert gj.pitch.grouped(6, [1.0, 2.0]).tolist() == [1, 2, 1, 2, 1, 2]


def test_si_nondim_round_trip():
    g = gj.GearPair(
        m_eq=0.7, k0=2.3e8, zeta=0.03, backlash=30e-6, Fm=450.0, omega_m=1.7e4,
        stiffness_harmonics=[0.25, 0.05], stiffness_phases=[0.1, -0.4],
        te_harmonics=[3e-6], te_phases=[0.3], force_harmonics=[20.0], force_phases=[1.0],
        delta_p=gj.pitch.random(21, 3e-6, seed=1), delta_g=gj.pitch.random(26, 2e-6, seed=2),
    )
    m = g.nondim()
    b = 15e-6
    wn = math.sqrt(2.3e8 / 0.7)
    assert float(m.Omega) == pytest.approx(1.7e4 / wn, rel=1e-14)
    assert float(m.Fm) == pytest.approx(450.0 / (2.3e8 * b), rel=1e-14)
    np.testing.assert_allclose(np.asarray(m.e), [3e-6 / b], rtol=1e-14)
    np.testing.assert_allclose(np.asarray(m.delta_p), g.delta_p / b, rtol=1e-14)
    back = m.to_gearpair()
    for name in ("m_eq", "k0", "zeta", "backlash", "Fm", "omega_m"):
        assert getattr(back, name) == pytest.approx(getattr(g, name), rel=1e-13), name
    for name in ("stiffness_harmonics", "stiffness_phases", "te_harmonics", "force_harmonics",
                 "delta_p", "delta_g"):
        np.testing.assert_allclose(getattr(back, name), getattr(g, name), rtol=1e-13, atol=1e-30)
    si = m.to_si(tau=wn, x=2.0, xdot=1.0, Omega=m.Omega)
    assert float(si.t) == pytest.approx(1.0)
    assert float(si.x) == pytest.approx(2.0 * b * 1e6)
    assert float(si.xdot) == pytest.approx(b * wn * 1e6)
    assert float(si.omega_m) == pytest.approx(1.7e4)


def test_from_torsional():
    Ip, Ig, Rp, Rg, T = 2e-3, 5e-3, 0.03, 0.04, 12.0
    g = gj.GearPair.from_torsional(Ip, Ig, Rp, Rg, T)
    assert g.m_eq == pytest.approx(Ip * Ig / (Ip * Rg**2 + Ig * Rp**2))
    assert g.Fm == pytest.approx(T / Rp)
    with pytest.raises(ValueError, match="I_p"):
        gj.GearPair.from_torsional(-1.0, Ig, Rp, Rg, T)


def test_contact_ratio_wave_closed_form():
    eps, ks, kd = 1.63, 1.0e8, 1.6e8
    k0, kappa, phi = gj.stiffness_from_contact_ratio(eps, ks, kd, n_harmonics=6)
    d, dk = eps - 1, kd - ks
    assert k0 == pytest.approx(ks + d * dk)
    n = np.arange(1, 7)
    np.testing.assert_allclose(kappa * k0, np.abs(2 * dk * np.sin(n * np.pi * d) / (n * np.pi)))
    # independent check: FFT of the sampled rectangular wave (double contact first)
    N = 1 << 16
    t = np.arange(N) / N
    wave = np.where(t < d, kd, ks)
    c = np.fft.rfft(wave) / N
    assert c[0].real == pytest.approx(k0, rel=1e-4)
    # k0 κ_n cos(2π n t + φ_n) has complex FFT coefficient (k0 κ_n / 2) e^{i φ_n}
    np.testing.assert_allclose(2 * np.abs(c[1:7]), kappa * k0, rtol=2e-3)
    np.testing.assert_allclose(np.angle(c[1:7] * np.exp(-1j * phi)), 0.0, atol=2e-3)
    g = gj.GearPair.from_contact_ratio(eps, ks, kd, n_harmonics=6)
    assert g.k0 == pytest.approx(k0)


BAD = [
    (dict(m_eq=0.0), "m_eq"), (dict(m_eq=-1.0), "m_eq"), (dict(k0=0.0), "k0"),
    (dict(k0=-5.0), "k0"), (dict(backlash=0.0), "backlash"), (dict(backlash=-1e-6), "backlash"),
    (dict(Zp=0), "Zp"), (dict(Zg=-3), "Zg"), (dict(Zp=2.5), "Zp"), (dict(zeta=-0.01), "zeta"),
    (dict(stiffness_harmonics=[1.0]), "stiffness"), (dict(stiffness_harmonics=[1.3]), "stiffness"),
    (dict(stiffness_harmonics=[0.7, 0.5], stiffness_phases=[0.0, np.pi]), "stiffness"),
    (dict(m_eq=float("nan")), "m_eq"), (dict(Fm=float("inf")), "Fm"),
    (dict(omega_m=float("nan")), "omega_m"), (dict(omega_m=0.0), "omega_m"),
    (dict(delta_p=np.zeros(20)), "delta_p"), (dict(delta_g=np.zeros(27)), "delta_g"),
    (dict(delta_p=np.full(21, np.nan)), "delta_p"),
    (dict(stiffness_harmonics=[0.1, 0.2], stiffness_phases=[0.0]), "stiffness_phases"),
    (dict(te_harmonics=[float("inf")]), "te_harmonics"),
]


@pytest.mark.parametrize("kw,field", BAD)
def test_bad_input_names_field(kw, field):
    with pytest.raises(ValueError, match=field):
        gj.GearPair(**kw)


def test_bad_input_message_has_value_and_range():
    with pytest.raises(ValueError, match=r"m_eq must be > 0.*-2\.0"):
        gj.GearPair(m_eq=-2.0)
    with pytest.raises(ValueError, match=r"Zp = 21.*\(20,\)"):
        gj.GearPair(delta_p=np.zeros(20))


@pytest.mark.parametrize("kw,field", [
    (dict(Omega=0.0), "Omega"), (dict(zeta=-1.0), "zeta"), (dict(kappa=[1.2]), "kappa"),
    (dict(delta_p=np.zeros(3)), "delta_p"), (dict(Omega=float("nan")), "Omega"),
])
def test_model_bad_input(kw, field):
    with pytest.raises(ValueError, match=field):
        gj.Model(**kw)


@pytest.mark.parametrize("call,field", [
    (lambda: gj.pitch.grouped(21, [1.0, 2.0]), "pattern"),
    (lambda: gj.pitch.damaged_tooth(21, 21, 1e-6), "tooth"),
    (lambda: gj.pitch.sinusoid(0, 1e-6), "Z"),
    (lambda: gj.stiffness_from_contact_ratio(2.5, 1e8, 1.5e8), "contact_ratio"),
    (lambda: gj.stiffness_from_contact_ratio(1.5, -1e8, 1.5e8), "k_single"),
    (lambda: gj.presets.get("nope"), "nope"),
])
def test_helpers_bad_input(call, field):
    with pytest.raises(ValueError, match=field):
        call()


def test_model_passes_through_jax_transforms():
    import jax
    import jax.numpy as jnp

    m = gj.presets.seed().nondim()
    leaves = jax.tree_util.tree_leaves(m)
    assert all(isinstance(x, jax.Array) for x in leaves)
    # jit, vmap and grad over a model
    k = jax.jit(lambda mm: mm.stiffness(0.3))(m)
    assert float(k) == pytest.approx(1 + 0.2 * math.cos(0.3))
    ms = jax.vmap(lambda om: eqx_replace_omega(m, om))(jnp.array([0.5, 1.0, 2.0]))
    assert ms.Omega.shape == (3,)
    g = jax.grad(lambda mm: mm.stiffness(0.3))(m)
    assert float(g.kappa[0]) == pytest.approx(math.cos(0.3))


def eqx_replace_omega(m, om):
    import equinox as eqx

    return eqx.tree_at(lambda mm: mm.Omega, m, om)
