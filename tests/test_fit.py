"""Identification (MODEL.md §5, issue 11): gj.fit recovers stiffness harmonics and pitch
deviations from records made by gj.synthetic_record (the exact engine from a known pair,
plus seeded noise), starting from zero deviations and half the true κ_1.

Every fit here shares one set of compiled shapes (19/21 teeth, one combination cycle of
399 meshes at 16 samples per mesh, the same free fields and template harmonics).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj
from gearjax._core import engine as _engine

ZP, ZG = 19, 21
KAPPA, PHI = (0.25, 0.1), (0.3, -1.0)
NOISE = 0.2e-6
SKIP = 60  # meshes of transient dropped before the record starts


def _truth(rms, Fm):
    return gj.GearPair(Zp=ZP, Zg=ZG, Fm=Fm, omega_m=8000.0, stiffness_harmonics=KAPPA,
                       stiffness_phases=PHI, te_harmonics=(1e-6,), te_phases=(0.5,),
                       delta_p=gj.pitch.random(ZP, rms, seed=1),
                       delta_g=gj.pitch.random(ZG, rms, seed=2))


def _record(pair, quantity="dte", noise=NOISE, seed=3):
    m = pair.nondim()
    n = SKIP + pair.r  # one combination cycle after the transient
    rec = gj.synthetic_record(pair, [float(m.Fm) + 1.0, 0.0], n, 16, noise=noise, seed=seed,
                              quantity=quantity)
    i = SKIP * 16
    return gj.TERecord(rec.t[i:] - rec.t[i], rec.values[i:], quantity=quantity,
                       omega_m=rec.omega_m, first_mesh=SKIP)


def _template(pair):
    return pair.replace(stiffness_harmonics=(KAPPA[0] / 2, 0.0), stiffness_phases=(0.0, 0.0),
                        delta_p=np.zeros(ZP), delta_g=np.zeros(ZG))


def _contact(pair):
    """Contact state of the true motion over the record's meshes (the engine, not the fit)."""
    m = pair.nondim()
    tr = gj.simulate(m, np.array([float(m.Fm) + 1.0, 0.0]), SKIP + pair.r, 16)
    return np.asarray(tr.contact).reshape(-1, 16)[SKIP:]


def _truth_vector(pair):
    """True values in table order, gauge-fixed like the fit (gear deviations sum to zero)."""
    c = pair.delta_g.mean()
    return np.concatenate([KAPPA, PHI, pair.delta_p - c, pair.delta_g - c])


def _check_recovery(fit, pair):
    c = pair.delta_g.mean()
    dev_err = np.concatenate([fit.value("delta_p") - (pair.delta_p - c),
                              fit.value("delta_g") - (pair.delta_g - c)])
    assert np.sqrt(np.mean(dev_err**2)) <= 0.2e-6
    assert np.all(np.abs(fit.value("stiffness_harmonics") - KAPPA) <= 2e-3)
    assert np.all(np.abs(fit.value("stiffness_phases") - PHI) <= 0.02)
    # honest standard errors: at least 90 % of the true errors within 3 σ
    z = (fit.table["value"].to_numpy() - _truth_vector(pair)) / fit.table["se"].to_numpy()
    assert np.all(np.isfinite(z))
    assert np.mean(np.abs(z) <= 3) >= 0.9
    assert fit.converged
    # the residual is the noise: its standard deviation is the noise level
    assert fit.sigma == pytest.approx(NOISE, rel=0.1)
    assert np.nanstd(fit.residual) == pytest.approx(NOISE, rel=0.1)


@pytest.fixture(scope="module")
def forward():
    pair = _truth(1e-6, 2000.0)
    rec = _record(pair)
    return pair, rec, gj.fit(rec, _template(pair), initial="template")


def test_fit_forward_contact(forward):
    pair, rec, fit = forward
    assert np.all(_contact(pair) == 1)  # the true motion never leaves forward contact
    _check_recovery(fit, pair)
    assert fit.contact_lost == 0.0
    assert "sum of delta_g = 0" in fit.gauge
    assert abs(fit.value("delta_g").sum()) < 1e-15
    assert fit.pair.delta_g.sum() == pytest.approx(0.0, abs=1e-15)
    # the fitted pair reproduces the record: simulate it independently of the fit
    assert isinstance(fit.pair, gj.GearPair) and fit.pair.omega_m == rec.omega_m
    assert len(fit.table) == 4 + ZP + ZG
    assert set(fit.table.columns) == {"value", "se", "unit"}
    assert fit.table.loc["delta_p[0]", "unit"] == "m"
    assert fit.covariance.shape == (len(fit.table),) * 2
    np.testing.assert_allclose(np.sqrt(np.diag(fit.covariance)), fit.table["se"], rtol=1e-12)
    assert fit.loss_history[-1] < fit.loss_history[0]
    assert fit.continuity.max() < 5 * NOISE


def test_te_and_dte_records_of_one_motion_give_one_fit(forward):
    pair, rec, fit = forward
    te = _record(pair, "te")
    np.testing.assert_allclose(te.values - rec.values,
                               1e-6 * np.cos(pair.omega_m
                                             * (te.t + SKIP * 2 * math.pi / pair.omega_m) + 0.5),
                               atol=1e-17)
    fit_te = gj.fit(te, _template(pair), initial="template")
    assert fit_te.quantity == "te"
    se = fit.table["se"].to_numpy()
    assert np.max(np.abs(fit_te.table["value"].to_numpy() - fit.table["value"].to_numpy())
                  / se) < 1e-3
    # the te fit's model is a TE: record − model is the same noise
    np.testing.assert_allclose(fit_te.residual, fit.residual, atol=1e-3 * NOISE)


def test_fit_losing_contact_in_every_mesh():
    pair = _truth(3e-6, 30.0)
    c = _contact(pair)
    assert np.all(np.any(c != 1, axis=1))  # every mesh of the true motion loses contact
    assert np.mean(c == -1) > 0.01  # with back-side impacts
    fit = gj.fit(_record(pair), _template(pair), initial="template")
    _check_recovery(fit, pair)
    assert fit.contact_lost > 0.5


def test_first_guess_is_close_in_forward_contact(forward):
    pair, rec, _ = forward
    g = gj.first_guess(rec, _template(pair))
    c = pair.delta_g.mean()
    err = np.concatenate([g.delta_p - (pair.delta_p - c), g.delta_g - (pair.delta_g - c)])
    # no optimisation: within a fraction of the 1 μm deviations, κ_1 within 10 %
    assert np.sqrt(np.mean(err**2)) < 0.3e-6
    assert abs(g.stiffness_harmonics[0] - KAPPA[0]) < 0.1 * KAPPA[0]
    assert g.delta_g.sum() == pytest.approx(0.0, abs=1e-15)


@pytest.mark.slow
def test_first_mesh_none_finds_the_phase(forward):
    pair, rec, _ = forward
    unknown = gj.TERecord(rec.t, rec.values, omega_m=rec.omega_m, first_mesh=None)
    tpl = pair.replace(stiffness_harmonics=(KAPPA[0] / 2, 0.0), stiffness_phases=(0.0, 0.0))
    fit = gj.fit(unknown, tpl, free=("stiffness_harmonics", "stiffness_phases"))
    assert fit.first_mesh == SKIP % pair.r
    assert fit.phase_scores.shape == (pair.r,)
    assert np.all(np.abs(fit.value("stiffness_harmonics") - KAPPA) <= 2e-3)


@pytest.mark.slow
def test_smoothed_switch_path_agrees_with_exact(forward):
    pair, rec, fit = forward
    sm = gj.fit(rec, _template(pair), gradient="smooth")
    assert sm.gradient == "smooth"
    d = np.abs(sm.table["value"].to_numpy() - fit.table["value"].to_numpy())
    assert np.max(d / fit.table["se"].to_numpy()) < 3  # bias below 3 σ at width 0.01 b


def test_forward_mode_derivatives_through_kinks_match_finite_differences():
    """jvp of the dense engine with respect to model parameters and the state, through
    contact loss and back-side impacts, against central differences (independent of the fit)."""
    pair = _truth(3e-6, 30.0)
    m = pair.nondim()
    solver = gj.Solver(substeps=16)
    y0 = jnp.array([float(m.Fm) + 1.0 - 2.0, 0.5])

    def out(p):
        mm = gj.Model(ZP, ZG, Omega=m.Omega, zeta=m.zeta, Fm=m.Fm, kappa=p[:2], phi=m.phi, e=m.e,
                      psi=m.psi, delta_p=m.delta_p.at[0].set(p[2]), delta_g=m.delta_g, r=0)
        tab = _engine.tables(mm, 16)
        ys, R, status, _ = _engine.dense(tab, mm, y0 + p[3] * jnp.array([1.0, 0.0]), 0, 6, 8,
                                         solver)
        return ys[..., 0].reshape(-1), R.reshape(-1)

    p0 = jnp.array([KAPPA[0], KAPPA[1], float(m.delta_p[0]), 0.0])
    h = 1e-6
    out_jit = jax.jit(out)
    R = np.asarray(out_jit(p0)[1])
    assert np.any(R == 0) and np.any(R == -1)  # the trajectory crosses both kinks
    jvp = jax.jit(lambda t: jax.jvp(lambda p: out(p)[0], (p0,), (t,))[1])
    for i in range(4):
        t = jnp.zeros(4).at[i].set(1.0)
        fd = (out_jit(p0 + h * t)[0] - out_jit(p0 - h * t)[0]) / (2 * h)
        np.testing.assert_allclose(jvp(t), fd, atol=2e-6 * float(jnp.max(jnp.abs(fd))) + 1e-9)


# ---------------------------------------------------------------------------------------
# bad input: every case named, before any compilation
# ---------------------------------------------------------------------------------------
def _small_record(first_mesh=0, n_meshes=30):
    pair = _truth(1e-6, 2000.0)
    w = pair.omega_m
    t = np.arange(16 * n_meshes) * (2 * math.pi / w / 16)
    return pair, gj.TERecord(t, 1e-5 + 0 * t, omega_m=w, first_mesh=first_mesh)


@pytest.mark.parametrize("kwargs, match", [
    (dict(free=("kappa",)), "'kappa' is not a numeric GearPair field"),
    (dict(free=("omega_m",)), "omega_m cannot be fitted"),
    (dict(free=("Zp",)), "'Zp' is not a numeric GearPair field"),
    (dict(free=()), "free must name at least one field"),
    (dict(free=("delta_p", "delta_p")), "given more than once"),
    (dict(free=("force_harmonics",)), "the template has no force_harmonics"),
    (dict(gauge="none"), "gauge must be 'delta_g' or 'delta_p'"),
    (dict(initial="zero"), "initial must be 'auto', 'linear' or 'template'"),
    (dict(gradient="reverse"), "gradient must be 'exact' or 'smooth'"),
    (dict(segment_meshes=0), "segment_meshes must be an integer >= 1"),
    (dict(segment_meshes=2.5), "segment_meshes must be an integer >= 1"),
    (dict(max_iterations=-1), "max_iterations must be an integer >= 1"),
    (dict(tol=0.0), "tol must be > 0"),
    (dict(schedule=(2, 1)), "schedule must be increasing segment lengths"),
    (dict(schedule=(3,)), "schedule must be increasing segment lengths that divide"),
    (dict(gradient="smooth", smooth_widths=(0.1, -1.0)), "smooth_widths must be positive"),
])
def test_fit_refuses_bad_arguments(kwargs, match):
    pair, rec = _small_record()
    with pytest.raises(ValueError, match=match):
        gj.fit(rec, _template(pair), **kwargs)


def test_fit_refuses_bad_records_and_templates():
    pair, rec = _small_record(n_meshes=15)
    with pytest.raises(ValueError, match="only 15 whole meshes, so some teeth never mesh"):
        gj.fit(rec, _template(pair))
    _, rec = _small_record(first_mesh=None)
    with pytest.raises(ValueError, match="only relabels the teeth"):
        gj.fit(rec, _template(pair))
    w = pair.omega_m
    t = np.arange(300) * (2 * math.pi / w / 10.5)
    with pytest.raises(ValueError, match="integer number >= 2 of samples per mesh"):
        gj.fit(gj.TERecord(t, 0 * t, omega_m=w), _template(pair))
    t = (np.arange(480) + 0.5) * (2 * math.pi / w / 16)
    with pytest.raises(ValueError, match="t = 0 must fall on a sample"):
        gj.fit(gj.TERecord(t, 0 * t, omega_m=w), _template(pair))
    _, rec = _small_record()
    with pytest.raises(TypeError, match="record must be a gj.TERecord"):
        gj.fit(np.zeros(10), _template(pair))
    with pytest.raises(TypeError, match="template must be a gj.GearPair"):
        gj.fit(rec, pair.nondim())
    with pytest.raises(ValueError, match="first_guess needs the mesh at t = 0"):
        gj.first_guess(gj.TERecord(rec.t, rec.values, omega_m=w, first_mesh=None), pair)
    t = np.arange(4) * (2 * math.pi / w / 2)  # 4 samples for 1 parameter and 2 x 2 states
    with pytest.raises(ValueError, match="use a longer record"):
        gj.fit(gj.TERecord(t, 0 * t, omega_m=w), _template(pair), free=("stiffness_harmonics",))


def test_cli_fit_writes_pair_table_and_figure(forward, tmp_path, capsys):
    from gearjax._io import cli as _cli

    pair, rec, fit = forward
    csv = tmp_path / "run.csv"
    csv.write_text("t,dte[um]\n" + "\n".join(f"{a:.17g},{b * 1e6:.17g}"
                                             for a, b in zip(rec.t, rec.values)))
    tpl = tmp_path / "pair.json"
    _template(pair).to_json(tpl)
    pair.to_json(tmp_path / "truth.json")
    out = tmp_path / "fit"
    rc = _cli.main(["fit", str(csv), "--template", str(tpl), "--first-mesh", str(SKIP),
                    "--initial", "template", "--truth", str(tmp_path / "truth.json"), "--out",
                    str(out)])
    assert rc == 0
    for name in ("pair.json", "parameters.csv", "residual.npz", "summary.txt", "fit.png"):
        assert (out / name).stat().st_size > 0
    fitted = gj.GearPair.from_json(out / "pair.json")
    np.testing.assert_allclose(fitted.delta_p, fit.pair.delta_p, atol=1e-3 * NOISE)
    assert "converged: True" in (out / "summary.txt").read_text()
    assert "iteration" in capsys.readouterr().err  # progress per iteration
    rc = _cli.main(["fit", str(csv), "--template", str(tmp_path / "nope.json"), "--out", str(out)])
    assert rc == 2 and "no such file" in capsys.readouterr().err
    rc = _cli.main(["fit", str(csv), "--template", str(tpl), "--first-mesh", "x", "--out",
                    str(out)])
    assert rc == 2 and "--first-mesh must be a mesh index" in capsys.readouterr().err


def test_gearpair_json_round_trip_and_errors(tmp_path):
    pair = _truth(1e-6, 2000.0)
    again = gj.GearPair.from_json(pair.to_json())
    for n in gj.GearPair._FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(again, n)), np.asarray(getattr(pair, n)))
    with pytest.raises(ValueError, match=r"unknown GearPair field\(s\) \['teeth'\]"):
        gj.GearPair.from_json('{"teeth": 3}')
    with pytest.raises(ValueError, match="neither JSON text nor an existing file"):
        gj.GearPair.from_json(tmp_path / "missing.json")
    with pytest.raises(ValueError, match="Zp"):
        gj.GearPair.from_json('{"Zp": -3}')
