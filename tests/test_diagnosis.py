"""Diagnosis from rig records (issue 28, MODEL.md §7): records from encoders (order tracking),
cluster signatures of a signal, and change detection against a healthy baseline.

References: order tracking against a TE known in closed form; the encoder record with a
wandering speed from tests/reference.py's scipy integrator (the varying-speed equation
written from MODEL.md, not gearjax's engine); signatures against `gj.classify` of the motion
that made the record. The diagnosis fits share the compiled shapes of tests/test_fit.py
(19/21 teeth, one combination cycle of 399 meshes at 16 samples per mesh, two stiffness
harmonics).
"""

import math
import subprocess
import sys

import numpy as np
import pytest

import gearjax as gj

ZP, ZG = 19, 21
RP, RG = 0.019, 0.021  # base radii in the ratio of the teeth
NOISE = 0.2e-6
SKIP = 60


# ---------------------------------------------------------------------------------------
# Records from encoders
# ---------------------------------------------------------------------------------------
def _te_true(phi):
    """A TE pattern of the mesh phase φ (from tooth 0's mesh start): mesh order, a
    once-per-pinion-revolution order and a gear-order term [m]."""
    return 1e-6 * np.sin(phi) + 0.5e-6 * np.cos(phi / ZP) + 0.3e-6 * np.sin(2 * phi / ZG + 0.4)


def _encoders(wander=0.01, n_mesh=150, spm=20.3, theta0=0.4):
    """Angles uniform in time with a ±wander sinusoidal mesh-frequency wander; the phase is
    known in closed form. Pinion tooth 0's mesh starts at θ_p = θ0 + 2πj, the gear's tooth 0 at
    φ = 2π Z_g j (mesh index 0 at φ = 0)."""
    w = 3000.0
    Tm = 2 * math.pi / w
    Tw = 37 * Tm

    def phase(t):
        return w * t + wander * w * Tw / (2 * math.pi) * (1 - np.cos(2 * math.pi * t / Tw)) + 0.3

    def angles(t):
        phi = phase(t)
        thp = phi / ZP + theta0
        return thp, (RP * thp - _te_true(phi) - 5e-6) / RG

    def when(which, target):
        """Times at which angle ``which`` (0 pinion, 1 gear) or the phase (2) reaches
        ``target``, by Newton's method on the closed forms (to 1e-15 s)."""
        f = (lambda t: angles(t)[which]) if which < 2 else phase  # noqa: E731
        t = np.interp(target, f(t_grid), t_grid)
        for _ in range(8):
            h = 1e-9
            t = t - (f(t) - target) / ((f(t + h) - f(t - h)) / (2 * h))
        return t

    t_grid = np.arange(0.0, n_mesh * Tm, Tm / spm)
    t = t_grid
    thp, thg = angles(t)
    inside = lambda x: x[(x > t[0]) & (x < t[-1])]  # noqa: E731
    return dict(t=t, phi=phase(t), theta_p=thp, theta_g=thg, w=w, when=when,
                tacho=inside(when(0, theta0 + 2 * math.pi * np.arange(1, 20))),
                tacho_g=inside(when(2, 2 * math.pi * ZG * np.arange(1, 20))))


def _record(e, **kw):
    return gj.TERecord.from_encoders(e["t"], e["theta_p"], e["theta_g"], base_radii=(RP, RG),
                                     teeth=(ZP, ZG), tacho=e["tacho"], tacho_g=e["tacho_g"],
                                     samples_per_mesh=20, detrend="mean", **kw)


def _phase_of(rec):
    """The mesh phase of each resampled sample (φ = 0 at mesh 0's start)."""
    return 2 * math.pi * (rec.first_mesh + np.arange(len(rec.t)) / 20)


def test_order_tracking_resamples_a_wandering_speed_to_the_mesh_angle():
    e = _encoders()
    rec = _record(e)
    assert rec.quantity == "te" and rec.samples_per_mesh == pytest.approx(20.0)
    assert rec.teeth == (ZP, ZG) and rec.base_radii == (RP, RG)
    # the mesh index comes from the two tachos: mesh 0 starts at φ = 0
    phi = _phase_of(rec)
    assert phi[0] >= e["phi"][0] and phi[0] - e["phi"][0] < 2 * math.pi
    ref = _te_true(phi)
    np.testing.assert_allclose(rec.values, ref - ref.mean(), atol=1e-10)
    # the speed fluctuation is the wander; the mean speed the mean mesh frequency
    assert rec.speed_fluctuation == pytest.approx(0.01, rel=0.05)
    assert rec.omega_m == pytest.approx((e["phi"][-1] - e["phi"][0]) / (e["t"][-1] - e["t"][0]))
    assert any("order tracking" in n for n in rec.notes)
    assert any("rad/s mean" in n and "% peak" in n for n in rec.notes)
    # a record from pulse times (2048 lines per revolution) agrees (elapsed-time method)
    lines = 2048
    pulses = [e["when"](i, 2 * math.pi * np.arange(int(th[0] / (2 * math.pi) * lines) + 1,
                                                   int(th[-1] / (2 * math.pi) * lines)) / lines)
              for i, th in enumerate((e["theta_p"], e["theta_g"]))]
    rp = gj.TERecord.from_pulses(*pulses, lines=(lines, lines), base_radii=(RP, RG),
                                 teeth=(ZP, ZG), tacho=e["tacho"], tacho_g=e["tacho_g"],
                                 samples_per_mesh=20, detrend="mean")
    assert rp.first_mesh == rec.first_mesh and any("elapsed-time" in n for n in rp.notes)
    ref_p = _te_true(_phase_of(rp))
    np.testing.assert_allclose(rp.values, ref_p - ref_p.mean(), atol=1e-10)


def test_dropouts_are_missing_never_invented_and_drift_is_removed():
    e = _encoders()
    thp, thg = e["theta_p"].copy(), e["theta_g"].copy()
    thp[500:540] = np.nan  # a dropout of two meshes
    t = e["t"].copy()
    keep = np.ones(len(t), bool)
    keep[1500:1530] = False  # samples lost from the time series: a gap in t
    drift = 2e-7 * e["theta_p"]  # a linear drift of the TE in the pinion angle
    rec = gj.TERecord.from_encoders(t[keep], thp[keep], (thg + drift / RG)[keep],
                                    base_radii=(RP, RG), teeth=(ZP, ZG), tacho=e["tacho"],
                                    tacho_g=e["tacho_g"], samples_per_mesh=20)
    phi = _phase_of(rec)
    miss = np.isnan(rec.values)
    # missing exactly where the resampled phase falls inside the dropout or the gap
    lo1, hi1 = e["phi"][499], e["phi"][540]
    lo2, hi2 = e["phi"][1499], e["phi"][1530]
    inside = ((phi > lo1) & (phi < hi1)) | ((phi > lo2) & (phi < hi2))
    np.testing.assert_array_equal(miss, inside)
    assert rec.missing == int(inside.sum()) and any("dropouts" in n for n in rec.notes)
    # a linear drift is removed with the offset (detrend="linear"): what is left is the
    # pattern less its own best line
    ref = _te_true(phi)
    ok = ~miss
    A = np.stack([np.ones(ok.sum()), phi[ok] - phi[0]], axis=1)
    c, *_ = np.linalg.lstsq(A, ref[ok], rcond=None)
    np.testing.assert_allclose(rec.values[ok], ref[ok] - A @ c, atol=1e-9)
    assert any("drift of -" in n for n in rec.notes)  # the drift lowers the TE


def test_load_encoders_csv_and_npz(tmp_path):
    e = _encoders(n_mesh=40)
    rec = _record(e)
    n = len(e["t"])
    tach = np.full(n, np.nan)
    tach[:len(e["tacho"])] = e["tacho"]
    tach_g = np.full(n, np.nan)
    tach_g[:len(e["tacho_g"])] = e["tacho_g"]
    rows = ["# a rig record", "t,theta_p[deg],theta_g[deg],tacho,tacho_g"]
    for i in range(n):
        vals = (e["t"][i], np.degrees(e["theta_p"][i]), np.degrees(e["theta_g"][i]), tach[i],
                tach_g[i])
        cells = ["" if np.isnan(v) else repr(float(v)) for v in vals]
        rows.append(",".join(cells))
    (tmp_path / "rig.csv").write_text("\n".join(rows) + "\n")
    a = gj.load_encoders(tmp_path / "rig.csv", base_radii=(RP, RG), teeth=(ZP, ZG),
                         samples_per_mesh=20, detrend="mean")
    np.testing.assert_allclose(a.values, rec.values, atol=1e-12)
    assert a.first_mesh == rec.first_mesh
    np.savez(tmp_path / "rig.npz", t=e["t"], theta_p=e["theta_p"], theta_g=e["theta_g"],
             tacho=e["tacho"], tacho_g=e["tacho_g"], unit="rad")
    b = gj.load_encoders(tmp_path / "rig.npz", base_radii=(RP, RG), teeth=(ZP, ZG),
                         samples_per_mesh=20, detrend="mean")
    np.testing.assert_allclose(b.values, rec.values, atol=1e-15)
    np.savez(tmp_path / "bad.npz", t=e["t"], theta_p=e["theta_p"])
    with pytest.raises(ValueError, match=r"encoder columns \['theta_g'\] missing"):
        gj.load_encoders(tmp_path / "bad.npz", base_radii=(RP, RG), teeth=(ZP, ZG))
    with pytest.raises(ValueError, match="unit='rad' but rig.csv says 'deg'"):
        gj.load_encoders(tmp_path / "rig.csv", base_radii=(RP, RG), teeth=(ZP, ZG), unit="rad")


def _bad(kind):
    e = _encoders(n_mesh=60)
    kw = dict(t=e["t"], theta_p=e["theta_p"], theta_g=e["theta_g"], base_radii=(RP, RG),
              teeth=(ZP, ZG), tacho=e["tacho"], tacho_g=e["tacho_g"])
    if kind == "backwards":
        thp = e["theta_p"].copy()
        thp[300] = thp[298]
        kw["theta_p"] = thp
    elif kind == "time":
        t = e["t"].copy()
        t[200] = t[198]
        kw["t"] = t
    elif kind == "ratio":
        kw["teeth"] = (ZP, ZG + 1)
        kw["base_radii"] = (RP, RG * (ZG + 1) / ZG)
    elif kind == "radii":
        kw["base_radii"] = (RP, RG * 1.01)
    elif kind == "tacho_revs":
        kw["tacho"] = e["tacho"][::2]  # every other pulse: two revolutions between pulses
    elif kind == "tacho_g_phase":
        Tm = 2 * math.pi / e["w"]
        kw["tacho_g"] = e["tacho_g"] + 0.4 * Tm
    elif kind == "tacho_g_gcd":
        kw.update(teeth=(18, 21), base_radii=(0.018, 0.021))
        kw["theta_p"] = e["theta_p"] * ZP / 18
        kw["tacho"] = np.interp(0.4 * ZP / 18 + 2 * math.pi * np.arange(1, 10), kw["theta_p"],
                                e["t"], right=np.nan)
        kw["tacho"] = kw["tacho"][np.isfinite(kw["tacho"])]
        kw["theta_g"] = (0.018 * kw["theta_p"] - _te_true(e["phi"])) / 0.021
        # the gear's tooth 0 one mesh after a pinion tooth-0 mesh: 1 is not a multiple of gcd 3
        Tm = 2 * math.pi / e["w"]
        kw["tacho_g"] = kw["tacho"][:1] + Tm
    elif kind == "infinite":
        thg = e["theta_g"].copy()
        thg[10] = np.inf
        kw["theta_g"] = thg
    return kw


@pytest.mark.parametrize("kind, match", [
    ("backwards", r"theta_p must be monotonic .* between samples 299 and 300"),
    ("time", r"t must be increasing .* t\[199\]"),
    ("ratio", r"theta_g / theta_p: .* teeth 19/22"),
    ("radii", r"base_radii: R_bp / R_bg = .* Zp / Zg = 19/21"),
    ("tacho_revs", r"tacho: the pinion turns 2 revolutions between pulses 0 and 1"),
    ("tacho_g_phase", r"tacho_g: the gear's pulse \d falls \+0.4\d* of a mesh"),
    ("tacho_g_gcd", r"tacho_g: .* multiple of gcd = 3 meshes"),
    ("infinite", r"theta_g must be finite or NaN \(a dropout\): sample 10"),
])
def test_bad_encoder_records(kind, match):
    with pytest.raises(ValueError, match=match):
        gj.TERecord.from_encoders(**_bad(kind))


def test_missed_encoder_pulse_and_bad_lines_are_refused():
    t = np.cumsum(np.full(200, 1e-4))
    bad = np.delete(t, 50)
    with pytest.raises(ValueError,
                       match=r"pulses_g: the interval after pulse 49 .* a missed pulse"):
        gj.TERecord.from_pulses(t, bad, lines=(100, 100), base_radii=(RP, RP), teeth=(ZP, ZP))
    with pytest.raises(ValueError, match=r"lines must be \(N_p, N_g\)"):
        gj.TERecord.from_pulses(t, t, lines=(100, 0.5), base_radii=(RP, RP), teeth=(ZP, ZP))


# ---------------------------------------------------------------------------------------
# Signatures
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("preset", ["tight_n1", "neighboring_p2"])
def test_signature_of_a_record_is_the_classification_of_its_motion(preset):
    pair = gj.presets.get(preset)
    y0 = gj.presets.initial_state(pair)
    W = 4 * pair.r if pair.r < 100 else 2 * pair.r  # N-1 needs two cycles, N-2 four
    mo = gj.classify(pair.nondim(), y0, n_transient=300, n_keep=W)
    rec = gj.synthetic_record(pair, y0, 300 + W, 16, noise=0.01 * pair.backlash / 2, seed=1)
    sizes = tuple(int(c) for c in np.atleast_1d(mo.cluster_sizes) if c > 0)
    for coords in ("delay", "velocity"):
        s = gj.signature(rec, pair=pair, n_transient=300, coordinates=coords)
        assert (s.label, s.micro_period, s.macro_period, s.n_clusters, s.cluster_sizes) == \
            (str(mo.label), int(mo.micro_period), int(mo.macro_period), int(mo.n_clusters), sizes)
        assert s.r == pair.r and s.orbit.shape == (s.micro_period, 2)
        # the noise estimate is the added noise (1 % of b)
        assert s.noise == pytest.approx(0.01, rel=0.15)
    # velocity coordinates at phase 0 are classify's section points, less the noise
    s = gj.signature(rec, pair=pair, n_transient=300, coordinates="velocity")
    pts = np.asarray(mo.points)[:s.micro_period]
    reps = len(s.points) // s.micro_period
    assert np.max(np.abs(s.orbit[:, 0] - pts[:, 0])) < 4 * 0.01 / math.sqrt(reps)


def test_signature_of_a_chaotic_record_is_aperiodic_and_bad_arguments():
    pair = gj.presets.chaos()  # its motion is chaos (tests/test_sections.py checks the presets)
    y0 = gj.presets.initial_state(pair)
    rec = gj.synthetic_record(pair, y0, 364, 16, noise=0.01 * pair.backlash / 2, seed=1)
    s = gj.signature(rec, pair=pair, n_transient=300)
    assert s.label == "aperiodic" and s.micro_period == 0 and s.residual > 10
    with pytest.raises(ValueError, match="signature needs the backlash and the combination period"):
        gj.signature(rec)
    with pytest.raises(ValueError, match="coordinates must be 'delay' or 'velocity'"):
        gj.signature(rec, pair=pair, coordinates="phase")
    with pytest.raises(ValueError, match=r"phase must be a fraction of a mesh in \[0, 1\)"):
        gj.signature(rec, pair=pair, phase=1.5)
    with pytest.raises(ValueError, match=r"r = 40 needs at least 80 \(two combination cycles\)"):
        gj.signature(rec, b=pair.backlash / 2, r=40, n_transient=300)
    with pytest.raises(ValueError, match=r"n_transient must be in \[0, 362\) meshes, got 363"):
        gj.signature(rec, pair=pair, n_transient=363)
    with pytest.raises(TypeError, match="signature needs a gj.TERecord or a gj.Fit"):
        gj.signature(np.zeros(10), pair=pair)


# ---------------------------------------------------------------------------------------
# Change detection
# ---------------------------------------------------------------------------------------
KAPPA, PHI = (0.25, 0.1), (0.3, -1.0)
DAMAGE = 3e-6  # pinion tooth 7


def _pair(delta_p):
    return gj.GearPair(Zp=ZP, Zg=ZG, Fm=2000.0, omega_m=3000.0, stiffness_harmonics=KAPPA,
                       stiffness_phases=PHI, delta_p=delta_p,
                       delta_g=gj.pitch.random(ZG, 1e-6, seed=2))


HEALTHY = _pair(gj.pitch.random(ZP, 1e-6, seed=1))
DAMAGED = HEALTHY.replace(delta_p=HEALTHY.delta_p + DAMAGE * (np.arange(ZP) == 7))


def _uniform(pair, seed):
    m = pair.nondim()
    rec = gj.synthetic_record(pair, [float(m.Fm) + 1.0, 0.0], SKIP + pair.r, 16, noise=NOISE,
                              seed=seed)
    i = SKIP * 16
    return gj.TERecord(rec.t[i:] - rec.t[i], rec.values[i:], omega_m=rec.omega_m, first_mesh=SKIP)


@pytest.fixture(scope="module")
def baseline():
    tpl = HEALTHY.replace(stiffness_harmonics=(0.1, 0.0), stiffness_phases=(0.0, 0.0),
                          delta_p=np.zeros(ZP), delta_g=np.zeros(ZG))
    return gj.fit(_uniform(HEALTHY, 3), tpl)


def _unchanged(d, damaged):
    t = d.table
    return (~((t["part"] == "pinion tooth") & (t["index"] == 7)) if damaged
            else np.ones(len(t), bool))


def test_damaged_tooth_found_and_nothing_else(baseline, tmp_path):
    d = gj.diagnose(_uniform(DAMAGED, 4), baseline)
    t = d.table
    assert list(d.changed.index) == ["delta_p[7]"]
    row = t.loc["delta_p[7]"]
    assert abs(row["change"] - DAMAGE) <= 3 * row["se"] and row["se"] < 0.05e-6
    assert str(d).startswith("pinion tooth 7: +2.9") or str(d).startswith("pinion tooth 7: +3")
    assert "significant; nothing else changed" in str(d) and "1 % over 44 tests, Holm" in str(d)
    # the unchanged teeth's z-scores are standard normal (calibrated standard errors)
    z = t["z"][_unchanged(d, True)].to_numpy()
    assert 0.7 < np.std(z) < 1.4 and np.max(np.abs(z)) < 4
    # the stiffness did not change, and is not flagged
    assert not t.loc["stiffness_harmonics[0]", "significant"]
    # save and load give the same diagnosis
    d.save(tmp_path / "diag")
    back = gj.Diagnosis.load(tmp_path / "diag")
    assert back.sentence == d.sentence
    np.testing.assert_array_equal(back.table["z"].to_numpy(), t["z"].to_numpy())
    np.testing.assert_array_equal(back.current.covariance, d.current.covariance)
    assert back.current.summary() == d.current.summary()
    # a fit given as the record is used as it is: the same diagnosis
    again = gj.diagnose(d.current, baseline)
    np.testing.assert_array_equal(again.table["z"].to_numpy(), t["z"].to_numpy())


@pytest.mark.slow
def test_healthy_record_flags_nothing(baseline):
    d = gj.diagnose(_uniform(HEALTHY, 5), baseline)
    assert len(d.changed) == 0 and str(d).startswith("No significant change")
    z = d.table["z"].to_numpy()
    assert 0.7 < np.std(z) < 1.4


def test_diagnose_bad_inputs(baseline):
    e = _encoders(n_mesh=60)
    other = gj.TERecord.from_encoders(e["t"], e["theta_p"] * ZP / 17, e["theta_g"] * ZG / 23,
                                      base_radii=(0.017, 0.023), teeth=(17, 23))
    with pytest.raises(ValueError,
                       match="baseline is for a 19/21 pair but the record .* 17/23 teeth"):
        gj.diagnose(other, baseline)
    import dataclasses

    geo = gj.GearGeometry(module=2e-3, teeth=(ZP, ZG), face_width=0.02)
    geo2 = gj.GearGeometry(module=2.5e-3, teeth=(ZP, ZG), face_width=0.02)
    with_geo = lambda g: gj.GearPair(**{**baseline.pair.to_dict(), "geometry": g})  # noqa: E731
    fb = dataclasses.replace(baseline, pair=with_geo(geo))
    fc = dataclasses.replace(baseline, pair=with_geo(geo2))
    with pytest.raises(ValueError, match="baseline module 0.002 but the current fit's 0.0025"):
        gj.diagnose(fc, fb)
    with pytest.raises(ValueError, match=r"alpha must be a false-alarm rate in \(0, 1\)"):
        gj.diagnose(baseline, baseline, alpha=5)
    with pytest.raises(TypeError, match="baseline must be a gj.Fit"):
        gj.diagnose(baseline, "fit_dir")
    with pytest.raises(ValueError, match="not a saved gj.Fit"):
        gj.Fit.load("/nonexistent/fit")
    # a record too short for the fit's unknowns says how many meshes it needs
    short = _uniform(HEALTHY, 5)
    n = 16 * 12
    short = gj.TERecord(short.t[:n], short.values[:n], omega_m=short.omega_m, first_mesh=SKIP)
    with pytest.raises(ValueError, match="needs a record of at least 21 meshes"):
        gj.diagnose(short, baseline)


# ---------------------------------------------------------------------------------------
# Slow: an encoder record with a wandering speed from an independent integrator; encoder
# records with dropouts; the false-alarm rate over several healthy records; the CLI
# ---------------------------------------------------------------------------------------
def _centred_error(fit, pair):
    """rms deviation error with each gear's common offset removed (what a record determines)."""
    ep = fit.value("delta_p") - pair.delta_p
    eg = fit.value("delta_g") - pair.delta_g
    return float(np.sqrt(np.mean(np.concatenate([ep - ep.mean(), eg - eg.mean()]) ** 2)))


@pytest.mark.slow
def test_encoder_record_with_speed_wander_fits_as_well_as_a_uniform_record(baseline):
    from reference import params, varying_speed_dte

    pair = HEALTHY
    m = pair.nondim()
    Om, T, b, wn = float(m.Omega), float(m.T), float(m.b), float(m.omega_n)
    Tw = 97 * T
    tau_end = (SKIP + pair.r + 1.5) * T
    tau = np.arange(0.0, tau_end, 0.97 * T / 16)
    x, ph = varying_speed_dte(params(m), lambda s: Om * (1 + 0.01 * np.sin(2 * np.pi * s / Tw)),
                              [float(m.Fm) + 1.0, 0.0], 0, tau_end, tau)
    ok = np.isfinite(x) & (tau >= SKIP * T)
    t, te = tau[ok] / wn, x[ok] * b + np.random.default_rng(5).normal(0.0, NOISE, ok.sum())
    thp = ph[ok] / ZP + 0.4
    thg = (RP * thp - te) / RG
    t_all = tau / wn
    tach = np.interp(2 * np.pi * ZP * np.arange(4, 30), ph, t_all, right=np.nan)
    tach_g = np.interp(2 * np.pi * ZG * np.arange(4, 30), ph, t_all, right=np.nan)
    rec = gj.TERecord.from_encoders(t, thp, thg, base_radii=(RP, RG), teeth=(ZP, ZG),
                                    tacho=tach[np.isfinite(tach)],
                                    tacho_g=tach_g[np.isfinite(tach_g)],
                                    samples_per_mesh=16)
    assert rec.speed_fluctuation == pytest.approx(0.01, rel=0.1)
    assert rec.first_mesh in (SKIP, SKIP + 1)
    tpl = baseline.pair.replace(stiffness_harmonics=(0.1, 0.0), stiffness_phases=(0.0, 0.0),
                                delta_p=np.zeros(ZP), delta_g=np.zeros(ZG))
    f_enc = gj.fit(rec, tpl)
    f_uni = gj.fit(_uniform(pair, 3), tpl)
    e_enc, e_uni = _centred_error(f_enc, pair), _centred_error(f_uni, pair)
    # the same deviation accuracy (measured: 1.13e-8 against 1.09e-8 m)
    assert e_enc <= 1.3 * e_uni and e_enc < 0.02e-6
    np.testing.assert_allclose(f_enc.value("stiffness_harmonics"), KAPPA, atol=1e-3)


@pytest.mark.slow
def test_damaged_tooth_found_in_encoder_records_with_dropouts(baseline):
    found = []
    for pair, seed in ((DAMAGED, 4), (HEALTHY, 5)):
        enc = gj.synthetic_encoders(pair, pair.r + 2, noise=NOISE, dropouts=0.02, seed=seed,
                                    n_transient=SKIP)
        rec = gj.TERecord.from_encoders(enc["t"], enc["theta_p"], enc["theta_g"],
                                        base_radii=enc["base_radii"], teeth=enc["teeth"],
                                        tacho=enc["tacho"], tacho_g=enc["tacho_g"],
                                        samples_per_mesh=16)
        assert rec.first_mesh == enc["first_mesh"] and rec.missing > 100
        d = gj.diagnose(rec, baseline)
        found.append(list(d.changed.index))
        if pair is DAMAGED:
            row = d.table.loc["delta_p[7]"]
            assert abs(row["change"] - DAMAGE) <= 3 * row["se"]
    assert found == [["delta_p[7]"], []]


@pytest.mark.slow
def test_false_alarm_rate_over_healthy_records(baseline):
    """Six healthy records against the baseline: none flags anything (at α = 1 % the chance of
    any flag in six is about 6 %), and the pooled z-scores are standard normal."""
    zs = []
    for seed in range(10, 16):
        d = gj.diagnose(_uniform(HEALTHY, seed), baseline)
        assert len(d.changed) == 0, d.sentence
        zs.append(d.table["z"].to_numpy())
    z = np.concatenate(zs)
    # the records share the baseline, so their z are correlated through it: the pooled spread
    # is still that of a unit normal (each record's own z are)
    assert 0.8 < np.std(z) < 1.25


@pytest.mark.slow
def test_cli_diagnose_in_a_subprocess(baseline, tmp_path):
    baseline.save(tmp_path / "base")
    rec = _uniform(DAMAGED, 4)
    np.savez(tmp_path / "rec.npz", t=rec.t, dte=rec.values, first_mesh=rec.first_mesh)
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "gearjax", "diagnose", str(tmp_path / "rec.npz"),
                        "--baseline", str(tmp_path / "base"), "--first-mesh", str(SKIP),
                        "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "pinion tooth 7: +" in p.stdout
    for n in ("diagnosis.csv", "summary.txt", "diagnosis.png", "current/pair.json"):
        assert (out / n).exists()
    back = gj.Diagnosis.load(out)
    assert list(back.changed.index) == ["delta_p[7]"]
    p = subprocess.run([sys.executable, "-m", "gearjax", "diagnose", str(tmp_path / "rec.npz"),
                        "--baseline", str(tmp_path / "nothing")], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 2 and "not a saved gj.Fit" in p.stderr
    # an encoder file needs base radii when the baseline pair has no drawing
    e = _encoders(n_mesh=40)
    np.savez(tmp_path / "rig.npz", t=e["t"], theta_p=e["theta_p"], theta_g=e["theta_g"])
    p = subprocess.run([sys.executable, "-m", "gearjax", "diagnose", str(tmp_path / "rig.npz"),
                        "--baseline", str(tmp_path / "base")], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 2 and "--base-radii R_BP R_BG is needed" in p.stderr


@pytest.mark.slow
def test_signature_of_a_fitted_model_is_the_records():
    """The fitted model of a record of neighboring_p2's N-2 (contact lost in every period) has
    the record's signature (the fit frees ζ and both gears' deviations from a template with ζ
    off by 20 %)."""
    pair = gj.presets.neighboring_p2()
    y0 = gj.presets.initial_state(pair)
    full = gj.synthetic_record(pair, y0, 300 + 4 * pair.r, 16, noise=0.01 * pair.backlash / 2,
                               seed=1)
    i = 300 * 16
    rec = gj.TERecord(full.t[i:] - full.t[i], full.values[i:], omega_m=full.omega_m, first_mesh=300)
    f = gj.fit(rec, pair.replace(zeta=pair.zeta * 1.2), free=("zeta", "delta_p"),
               segment_meshes=1)
    s_rec, s_fit = gj.signature(rec, pair=pair), gj.signature(f)
    assert s_fit.source == "fitted model" and s_rec.label == "N-2"
    assert (s_fit.label, s_fit.micro_period, s_fit.n_clusters, s_fit.cluster_sizes) == \
        (s_rec.label, s_rec.micro_period, s_rec.n_clusters, s_rec.cluster_sizes)
    # the model is the record less its noise: its section points are the record's averaged ones
    assert np.max(np.abs(s_fit.orbit - s_rec.orbit)) < 0.02
