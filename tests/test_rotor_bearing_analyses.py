"""Every analysis on the geared rotor–bearing pair (MODEL.md §8.1), through the seam.

The references do not come from the code under test: the trace of the linear part is
constant (so the Lyapunov exponents sum to it and the Floquet multipliers multiply to
exp(trace · period), Liouville), and states, contact regions and the grazing of a bearing
are checked against `tests/rb_reference.py` (scipy DOP853 at rtol 1e-12, stopped at every
switch of every clearance). The pair is `neighboring_p2` (Ω = 2, F̄_m = 0.3, κ_1 = 0.3,
r = 21) with μ_p = 0.6, μ_g = 0.9, γ_p = 2, γ_g = 3, β_p = 0.4, β_g = 0.7: its steady
motion is an N-1 orbit with the mesh in forward contact and both bearings closed
(ȳ_p < −β_p, ȳ_g > β_g), the static state's regions.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from rb_reference import delta_k, rb_flow, rb_params

import gearjax as gj
from gearjax.internal import as_system

PAIR = dict(mu_p=0.6, mu_g=0.9, gamma_p=2.0, gamma_g=3.0, beta_p=0.4, beta_g=0.7)
#: the dataset columns of the pair's contact statistics, one per clearance and side
COLUMNS = ["contact_mesh.forward", "contact_mesh.lost", "contact_mesh.back",
           "contact_bearing_p.closed_plus", "contact_bearing_p.free",
           "contact_bearing_p.closed_minus", "contact_bearing_g.closed_plus",
           "contact_bearing_g.free", "contact_bearing_g.closed_minus"]
#: the steady orbit's contact: mesh forward, pinion bearing closed below, gear's above
STEADY = np.array([1.0, 0, 0, 0, 0, 1.0, 1.0, 0, 0])


@pytest.fixture(scope="module")
def rb():
    return gj.RotorBearing(gj.presets.get("neighboring_p2").nondim(), **PAIR)


@pytest.fixture(scope="module")
def y0(rb):
    return np.asarray(rb.static_state())


@pytest.fixture(scope="module")
def orbit(rb, y0):
    return gj.find_periodic_orbit(rb, y0, 1)


@pytest.fixture(scope="module")
def ref42(rb, y0):
    """The reference state 42 meshes (two combination cycles) after the static state."""
    return rb_flow(rb, y0, 0, 42)


def _regions(rb, t, z):
    """The reference's contact fractions (9,) of samples z (N, 6) at times t from the start
    of mesh 0, in the dataset's column order (a mesh without static error: Δ = δ_k)."""
    P = rb_params(rb)
    delta = np.array([delta_k(P, int(k)) for k in np.floor(t / float(rb.mesh.T))])
    s = z[:, 0] + z[:, 1] - z[:, 2] - delta
    cols = []
    for u, b in ((s, 1.0), (z[:, 1], P["beta_p"]), (z[:, 2], P["beta_g"])):
        cols += [np.mean(u > b), np.mean(np.abs(u) <= b), np.mean(u < -b)]
    return np.array(cols)


# -- Lyapunov exponents, shooting, Floquet ---------------------------------------------------
def test_lyapunov_six_exponents_sum_to_the_trace(rb, y0):
    lyap = gj.lyapunov_spectrum(rb, y0, 60, transient=30)
    ex = np.asarray(lyap.exponents)
    assert ex.shape == (6,) and int(lyap.status) == 0 and np.all(np.isfinite(ex))
    # the trace of the linear part is the same in every region: Σ λ_i = trace exactly
    assert abs(ex.sum() - float(rb.trace())) < 1e-8
    assert np.all(ex < 0)  # a stable orbit (its Floquet multipliers are inside the circle)


def test_periodic_orbit_against_the_reference_and_floquet_liouville(rb, orbit):
    assert bool(orbit.converged) and orbit.n == 1 and orbit.steps == 21
    # the shooting's fixed point of the macro map (r = 21 meshes) is one of scipy's flow
    assert np.max(np.abs(rb_flow(rb, orbit.y, 0, 21) - orbit.y)) < 1e-8
    fl = gj.floquet(rb, orbit)
    mu = np.asarray(fl.multipliers)
    assert mu.shape == (6,) and np.asarray(fl.monodromy).shape == (6, 6)
    # Liouville: det M = Π μ_i = exp(trace · n r T), T = 2π/Ω (the macro map: r meshes)
    period = orbit.n * 21 * 2 * np.pi / float(rb.mesh.Omega)
    assert abs(np.sum(np.log(np.abs(mu))) - float(rb.trace()) * period) < 1e-6
    assert bool(fl.stable) == bool(np.max(np.abs(mu)) < 1) and bool(fl.stable)


# -- sections, classification --------------------------------------------------------------
def test_poincare_micro_and_macro_against_the_reference(rb, y0, ref42):
    micro = gj.poincare(rb, y0, 42, 22, "micro")
    macro = gj.poincare(rb, y0, 2, 2, "macro")
    assert micro.points.shape == (22, 6) and macro.points.shape == (2, 6)
    assert micro.first == 42 and macro.first == 42 and macro.r == 21
    assert np.max(np.abs(micro.points[0] - ref42)) < 1e-8
    assert np.max(np.abs(macro.points[0] - ref42)) < 1e-8
    np.testing.assert_allclose(macro.points[1], micro.points[21], atol=1e-10)
    # the contact of the run, per clearance: the static regions throughout
    for sec in (micro, macro):
        assert int(sec.status) == 0
        np.testing.assert_allclose(np.asarray(sec.contact), STEADY, rtol=0, atol=1e-12)
        assert float(sec.impacts) == 0


@pytest.mark.slow
def test_classify_names_the_n1_orbit_with_contact_per_clearance(rb, y0, orbit):
    mo = gj.classify(rb, y0, n_transient=210, lyapunov=False)
    assert mo.label == "N-1" and int(mo.micro_period) == 21 and int(mo.macro_period) == 1
    assert np.max(np.abs(mo.points[0] - orbit.y)) < 1e-6
    # the reference over the orbit's 21 meshes: every sample in the static regions
    t = np.linspace(0, 21 * float(rb.mesh.T), 21 * 64, endpoint=False)
    _, z = rb_flow(rb, orbit.y, 0, 21, t_eval=t)
    np.testing.assert_array_equal(_regions(rb, t, z), STEADY)
    np.testing.assert_allclose(np.asarray(mo.contact), STEADY, rtol=0, atol=1e-12)


# -- bifurcation diagram, sweep ------------------------------------------------------------
@pytest.mark.slow
def test_bifurcation_over_omega_has_per_clearance_columns(rb, y0, orbit):
    ics = np.stack([y0, y0 + [0.5, 0, 0, 1.0, 0, 0]])
    vals = [1.9, 2.0, 2.1]
    bif = gj.bifurcation(rb, "Omega", vals, ics=ics, n_transient=210, n_keep=42,
                         lyapunov=False)
    assert [c for c in bif.data_vars if c.startswith("contact_")] == COLUMNS
    assert bif.y.shape == (3, 2, 42, 6) and np.all(bif.status.values == 0)
    assert np.all(bif.label.values == "N-1") and np.all(bif.micro_period.values == 21)
    # at Ω = 2 both settle on the orbit; at every Ω the first sample is a fixed point of
    # the reference's macro map (21 meshes)
    assert np.max(np.abs(bif.y.values[1, :, 0] - orbit.y)) < 1e-6
    for j, om in enumerate(vals):
        y = bif.y.values[j, 0, 0]
        assert np.max(np.abs(rb_flow(as_system(rb).with_parameter("Omega", om).rb, y, 0, 21)
                             - y)) < 1e-6
    for c, want in zip(COLUMNS, STEADY):
        np.testing.assert_allclose(bif[c].values, want, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_sweep_over_omega(rb, y0):
    sw = gj.sweep(rb, "Omega", [1.95, 2.05], direction="up", y0=y0,
                  n_transient=210, n_keep=42)
    assert [c for c in sw.data_vars if c.startswith("contact_")] == COLUMNS
    assert np.all(sw.label.values == "N-1")
    for c, want in zip(COLUMNS, STEADY):
        np.testing.assert_allclose(sw[c].values, want, rtol=0, atol=1e-12)


# -- basins, fractions, tracking, operating map -------------------------------------------
@pytest.mark.slow
def test_basins_on_a_slice_and_fractions_of_six_d_states(rb, y0, orbit):
    bs = gj.basins(rb, x=(2.0, 3.4, 8), v=(-1.0, 1.0, 8), plane=(0, 3), fixed=y0,
                   max_meshes=420)
    assert bs.basin.shape == (8, 8) and np.all(bs.basin.values == 0)
    assert list(bs.label.values) == ["N-1"] and float(bs.fraction[0]) == 1.0
    assert [c for c in bs.data_vars if c.startswith("contact_")] == COLUMNS
    np.testing.assert_allclose([float(bs[c][0]) for c in COLUMNS], STEADY, rtol=0, atol=1e-12)
    ics = np.stack([y0, y0 + [0.3, 0.05, -0.05, 0.5, 0.1, 0.1], orbit.y])
    bf = gj.basin_fractions(rb, ics, max_meshes=420)
    assert np.all(bf.fate.values == 0) and float(bf.fraction[0]) == 1.0
    assert list(bf.label.values) == ["N-1"]


@pytest.mark.slow
def test_track_attractors_and_operating_map(rb, y0):
    ics = np.stack([y0, y0 + [0.3, 0.05, -0.05, 0.5, 0.1, 0.1]])
    tr = gj.track_attractors(rb, "Omega", [1.95, 2.05], ics=ics, seeds=0, max_meshes=420)
    assert bool(np.all(tr.present.values[:, 0])) and np.all(tr.fate.values == 0)
    assert np.all(tr.label.values[:, 0] == "N-1")
    for j, om in enumerate([1.95, 2.05]):  # each point a fixed point of the reference's
        at = as_system(rb).with_parameter("Omega", om).rb  # macro map, with its amplitude
        p = tr.points.values[j, 0, 0]
        t = np.arange(21 * 256) * float(at.mesh.T) / 256
        y1, z = rb_flow(at, p, 0, 21, t_eval=t)
        assert np.max(np.abs(y1 - p)) < 1e-8
        # the DTE's half peak-to-peak, sampled with step h, is within |x''|max h²/8 below
        # the true one: 32 a mesh (gearjax) against 256 (the reference)
        amp = 0.5 * (z[:, 0].max() - z[:, 0].min())
        h = float(at.mesh.T) / 256
        acc = 2.0 * np.max(np.abs(np.diff(z[:, 3]))) / h  # |x''|max, with a margin
        assert amp - acc * (8 * h) ** 2 / 8 < float(tr.amplitude[j, 0]) < amp + acc * h**2 / 8
    om = gj.operating_map(rb, {"Omega": [1.95, 2.05], "Fm": [0.25, 0.3]}, ics=ics, seeds=0,
                          max_meshes=420)
    assert om.n_attractors.shape == (2, 2) and np.all(om.n_attractors.values == 1)
    assert np.all(om.contact_loss.values[om.present.values] == 0)


# -- shocks, load step ---------------------------------------------------------------------
@pytest.mark.slow
def test_shock_robustness_torque(rb, y0):
    ics = np.stack([y0, y0 + [0.3, 0.05, -0.05, 0.5, 0.1, 0.1]])
    bf = gj.basin_fractions(rb, ics, max_meshes=420)
    sh = gj.shock_robustness(rb, bf, 0, directions="torque", n_directions=2, max_shock=1.0,
                             phases=[0])
    d = sh.direction_vector.values
    # a torque impulse: Δx̄' alone, both ways, from the orbit's state at phase 0
    np.testing.assert_array_equal(d, [[0, 0, 0, 1.0, 0, 0], [0, 0, 0, -1.0, 0, 0]])
    assert np.max(np.abs(sh.state.values[0] - bf.points.values[0, 0])) < 1e-12
    # the only attractor: no fatal shock up to max_shock, and the reference agrees — the
    # largest shock each way returns to the orbit (multipliers |μ| <= 0.18 per 21 meshes)
    assert np.all(sh.destination.values == -3) and np.all(np.isnan(sh.shock.values))
    for e in d:
        back = rb_flow(rb, sh.state.values[0] + 1.0 * e, 0, 147)
        assert np.max(np.abs(back - sh.state.values[0])) < 1e-3


@pytest.mark.slow
def test_load_step_against_the_reference(rb, y0):
    ls = gj.load_step(rb, 0.25, param="Fm", at_mesh=21, n_meshes=42, y0=y0)
    assert ls.state.shape == (42, 16, 6) and np.all(np.isfinite(ls.state.values))
    np.testing.assert_array_equal(ls.Fm.values, [0.3] * 21 + [0.25] * 21)
    # from y0 at mesh 0, the load 0.3 until mesh 21 and 0.25 from then on
    ref21 = rb_flow(rb, y0, 0, 21)
    assert np.max(np.abs(ls.state.values[21, 0] - ref21)) < 1e-8
    ref41 = rb_flow(as_system(rb).with_parameter("Fm", 0.25).rb, ref21, 21, 20)
    assert np.max(np.abs(ls.state.values[41, 0] - ref41)) < 1e-8


# -- continuation: a bearing opens ---------------------------------------------------------
def _grazing_pair():
    """A perfect mesh (r = 1) at Ω = 2.4 with γ_g = 3.5: as κ_1 grows from 0.3, the gear's
    bearing opens first (ȳ_g reaches β_g near κ_1 ≈ 0.32), the pinion's near 0.415."""
    m = gj.presets.get("perfect_p2").nondim()
    rb = gj.RotorBearing(m, **{**PAIR, "gamma_g": 3.5})
    return as_system(rb).with_parameter("Omega", 2.4).rb


@pytest.mark.slow
def test_continuation_locates_and_names_the_opening_bearing():
    rbc = _grazing_pair()
    orb = gj.find_periodic_orbit(rbc, rbc.static_state(), 1)
    br = gj.continue_orbit(rbc, orb, "kappa1", 0.35, ds=0.01, ds_max=0.02)
    assert list(br.region.values) == [c[len("contact_"):] for c in COLUMNS]
    graz = [e for e in json.loads(br.attrs["events"]) if e["type"] == "grazing"]
    assert [e["clearance"] for e in graz] == ["bearing_g"]
    k_ev, y_ev = graz[0]["param"], np.asarray(graz[0]["state"])
    assert 0.30 < k_ev < 0.35
    # the reference at the event: the orbit closes, ȳ_g's minimum touches +β_g, the
    # pinion's bearing and the mesh stay clear of their surfaces
    at = as_system(rbc).with_parameter("kappa1", k_ev).rb
    T = float(at.mesh.T)
    t = np.linspace(0.0, T, 4097)
    y1, z = rb_flow(at, y_ev, 0, 1, t_eval=t)
    assert np.max(np.abs(y1 - y_ev)) < 1e-7
    assert abs(z[:, 2].min() - float(at.beta_g)) < 1e-6
    assert z[:, 1].max() < -float(at.beta_p) - 0.01
    assert (z[:, 0] + z[:, 1] - z[:, 2]).min() > 1.01
    # past the event the gear's bearing is free part of the period (scipy switches on it)
    i = int(np.argmax(br.param.values > k_ev + 1e-3))
    log: list = []
    rb_flow(as_system(rbc).with_parameter("kappa1", float(br.param[i])).rb,
            br.y.values[i], 0, 1, log=log)
    assert {c for _, _, c, _ in log} == {2}
    assert float(br.contact.sel(region="bearing_g.free")[i]) > 0
    assert float(br.contact.sel(region="bearing_g.free")[0]) == 0


# -- bad input -----------------------------------------------------------------------------
@pytest.mark.parametrize("field,value", [("mu_p", -0.5), ("gamma_g", 0.0),
                                         ("beta_p", -0.1), ("gamma_p", np.nan),
                                         ("mu_g", np.inf), ("zeta_g", -0.01)])
def test_bad_bearing_parameters_are_named(field, value):
    with pytest.raises(ValueError, match=field):
        gj.RotorBearing(gj.Model(), **{**PAIR, field: value})


def test_wrong_dimension_states_are_refused(rb):
    with pytest.raises(ValueError, match=r"\(6,\)"):
        gj.iterate(rb, np.array([1.0, 0.0]), 3)
    with pytest.raises(ValueError, match="6"):
        gj.lyapunov_spectrum(rb, np.array([1.0, 0.0]), 10, transient=0)
    with pytest.raises(ValueError, match="6"):
        gj.basin_fractions(rb, np.zeros((3, 2)), max_meshes=21)


def test_a_diverging_batch_element_is_flagged_not_fatal(rb, y0):
    Y = np.stack([y0, y0 + [0.0, 0, 0, 1e300, 0, 0], y0 + [0.1, 0, 0, 0, 0, 0]])
    it = gj.iterate(rb, Y, 5, last_only=True)
    st = np.asarray(it.status)
    assert st[1] != 0 and st[0] == 0 and st[2] == 0
    ref = rb_flow(rb, Y[2], 0, 5)
    assert np.max(np.abs(np.asarray(it.y)[2] - ref)) < 1e-8
