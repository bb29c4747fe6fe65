"""Gear geometry (issue 25, part 1): derived quantities against published and closed-form
values, ISO 6336-1 method B stiffness, the JSON round trip, and the geometry that cannot
mesh refused by name."""

import math

import numpy as np
import pytest

import gearjax as gj
from gearjax._core.geometry import inv, inv_inverse


def test_shifted_pair_against_the_published_example():
    # KHK Gears, "Gear Technical Reference", table of positive-shifted spur gears: m = 3,
    # z = 12/24, x = 0.6/0.36, alpha = 20 deg: inv aw = 0.034316, aw = 26.0886 deg,
    # centre distance 56.4999 mm, tip diameters 44.840/79.400, root 32.100/66.660 mm
    g = gj.GearGeometry(module=3e-3, teeth=(12, 24), face_width=0.02, profile_shift=(0.6, 0.36))
    assert abs(inv(g.working_pressure_angle) - 0.034316) < 5e-7
    assert abs(math.degrees(g.working_pressure_angle) - 26.0886) < 5e-5
    assert abs(g.working_center_distance * 1e3 - 56.4999) < 5e-4
    assert [round(2e3 * r, 3) for r in g.tip_radius] == [44.840, 79.400]
    assert [round(2e3 * r, 3) for r in g.root_radius] == [32.100, 66.660]
    # zero backlash at the distance the shifts make, and no tip reduction below zero
    assert abs(g.backlash) < 1e-15 and g.tip_shortening > 0


def test_standard_pair_closed_forms():
    g = gj.GearGeometry(module=1e-3, teeth=(20, 20), face_width=0.01)
    # ISO 21771: eps_alpha of a standard 20/20 pair, 20 deg, h_a* = 1: 1.5568
    assert abs(g.contact_ratio - 1.5568) < 1e-4
    assert g.working_pressure_angle == pytest.approx(math.radians(20.0), abs=1e-12)
    assert g.working_center_distance == pytest.approx(0.020, rel=1e-12)
    assert g.base_radius[0] == pytest.approx(0.010 * math.cos(math.radians(20)), rel=1e-15)
    # tooth thickness at the tip of a standard 20-tooth gear: 0.7000 m (published tables
    # of s_a/m for z = 20: 0.70)
    assert abs(g.tip_thickness[0] / 1e-3 - 0.70) < 0.01
    # the involute function and its inverse
    for a in (0.1, 0.35, 0.6, 1.0):
        assert inv_inverse(inv(a)) == pytest.approx(a, abs=1e-13)


def test_backlash_from_allowances_and_centre_distance():
    base = dict(module=2e-3, teeth=(21, 26), face_width=0.02)
    g = gj.GearGeometry(**base, thickness_allowance=(20e-6, 30e-6))
    # at the reference distance (alpha_w = alpha) the allowances add up
    assert g.backlash == pytest.approx(50e-6, rel=1e-12)
    assert g.normal_backlash == pytest.approx(50e-6 * math.cos(math.radians(20)), rel=1e-12)
    # a centre distance 1 µm beyond the reference one: j_n = 2 Δa sin(alpha) to first order
    h = gj.GearGeometry(**base, center_distance=0.047 + 1e-6)
    assert h.normal_backlash == pytest.approx(2e-6 * math.sin(math.radians(20)), rel=1e-3)


def test_equivalent_mass_of_solid_discs():
    g = gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02)
    I1, I2 = g.inertia
    rf1 = 0.021 - 2.5e-3
    assert I1 == pytest.approx(7850 * 0.02 * math.pi * rf1 ** 4 / 2, rel=1e-12)
    rb1, rb2 = g.base_radius
    assert g.m_eq == pytest.approx(1 / (rb1 ** 2 / I1 + rb2 ** 2 / I2), rel=1e-12)


def test_iso6336_method_b():
    g = gj.GearGeometry(module=4e-3, teeth=(40, 80), face_width=0.04)
    s = gj.iso6336_stiffness(g)
    q = 0.04723 + 0.15551 / 40 + 0.25791 / 80  # eq. (102) for x = 0
    assert s["c_th"] == pytest.approx(1 / q, rel=1e-12)
    assert s["c_single"] == pytest.approx(1 / q * 0.8 * 0.975, rel=1e-12)  # C_B for h_fP = 1.25 m
    assert s["c_mesh"] == pytest.approx(s["c_single"] * (0.75 * g.contact_ratio + 0.25), rel=1e-12)
    # the standard's approximate single stiffness of solid steel spur gears, c' ≈ 14 N/(mm µm)
    assert abs(s["c_single"] - 14.0) < 1.0
    assert s["k_mesh"] == pytest.approx(s["c_mesh"] * 40 * 1e6, rel=1e-12)
    light = gj.iso6336_stiffness(g, load_per_width=50.0)
    assert light["c_single"] == pytest.approx(s["c_single"] * 0.5 ** 0.25, rel=1e-12)


def test_json_round_trip():
    g = gj.GearGeometry(module=3e-3, teeth=(12, 24), face_width=0.02, profile_shift=(0.6, 0.36),
                        thickness_allowance=(1e-5, 2e-5), bore=(0.01, 0.02))
    back = gj.GearGeometry.from_json(g.to_json())
    assert back == g and back.m_eq == g.m_eq


@pytest.mark.parametrize("kw, match", [
    (dict(module=-1e-3), "module must be"),
    (dict(module=float("nan")), "module"),
    (dict(teeth=(4, 30)), r"teeth\[0\] must be >= 5"),
    (dict(teeth=(20,)), "teeth must be two integers"),
    (dict(pressure_angle_deg=40.0), r"pressure_angle_deg must be in \(10, 35\)"),
    (dict(teeth=(12, 30)),
     r"profile_shift\[0\] = 0.0 undercuts gear 0 \(z = 12\) beyond the practical limit: "
     r"allowed x >= 0\.1170"),
    (dict(teeth=(12, 30), profile_shift=(1.2, 0.0)), "pointed teeth"),
    (dict(center_distance=0.040), "below the zero-backlash distance"),
    (dict(bore=(0.05, 0.0)), r"bore\[0\]"),
    (dict(poisson=0.6), r"poisson must be in \[0, 0.5\)"),
    (dict(thickness_allowance=(-1e-6, 0.0)), r"thickness_allowance\[0\] must be >= 0"),
    (dict(dedendum_factor=0.9), "dedendum_factor must exceed"),
])
def test_geometry_that_cannot_mesh_is_refused(kw, match):
    base = dict(module=2e-3, teeth=(21, 26), face_width=0.02)
    with pytest.raises(ValueError, match=match):
        gj.GearGeometry(**{**base, **kw})


def test_contact_ratio_below_one_is_refused():
    # a stub tooth (h_a* = 0.5) on small gears: eps_alpha < 1
    with pytest.raises(ValueError, match="contact ratio is 0.8"):
        gj.GearGeometry(module=2e-3, teeth=(20, 20), face_width=0.02, addendum_factor=0.5,
                        dedendum_factor=0.75)


from gearjax._core.geometry import mesh_stiffness_waveform, stiffness_harmonics  # noqa: E402


@pytest.fixture(scope="module")
def waveform():
    g = gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02, bore=(0.01, 0.012))
    return g, *mesh_stiffness_waveform(g, n=2048)


def test_double_pair_share_is_the_contact_ratio_minus_one(waveform):
    g, t, k, pairs = waveform
    assert set(pairs.tolist()) == {1, 2}
    assert abs(np.mean(pairs == 2) - (g.contact_ratio - 1)) <= 1.0 / len(t)
    # double contact first (a new pair enters at t = 0), and stiffer than single contact
    assert np.all(pairs[t < g.contact_ratio - 1 - 1e-3] == 2)
    assert k[pairs == 2].min() > k[pairs == 1].max()


def test_mean_stiffness_in_the_range_of_steel_spur_gears(waveform):
    g, t, k, pairs = waveform
    per_width = k.mean() / (g.face_width * 1e3) / 1e6  # N/(mm µm)
    iso = gj.iso6336_stiffness(g)["c_mesh"]
    # steel spur gears: c_γα of 10–25 N/(mm µm); ISO 6336-1 method B within a quarter
    assert 10.0 < per_width < 25.0 and abs(per_width / iso - 1) < 0.25


def test_fourier_series_to_its_stated_bound(waveform):
    g, t, k, pairs = waveform
    for tol in (0.1, 0.05, 0.02):
        k0, kappa, phi, err = stiffness_harmonics(t, k, tol=tol)
        assert err <= tol and k0 == pytest.approx(k.mean(), rel=1e-12)
        series = k0 * (1 + np.sum(kappa[:, None]
                                  * np.cos(2 * np.pi * np.arange(1, len(kappa) + 1)[:, None]
                                           * t[None] + phi[:, None]), axis=0))
        assert np.sqrt(np.mean((series - k) ** 2)) / k0 == pytest.approx(err, rel=1e-9)
        # the fewest: one harmonic less misses the bound
        assert stiffness_harmonics(t, k, n_harmonics=len(kappa) - 1)[3] > tol \
            if len(kappa) > 1 else True
    # the fundamental's phase: the centre of the double-contact zone, as the rectangular wave
    assert phi[0] == pytest.approx(-math.pi * (g.contact_ratio - 1), abs=0.05)


from gearjax._core.geometry import pitch_from_grade, pitch_tolerances  # noqa: E402


@pytest.mark.parametrize("m, z, grade",
                         [(2e-3, 21, 5), (2e-3, 21, 8), (5e-3, 60, 6), (1e-3, 100, 4)])
def test_pitch_tolerances_are_the_standards_formulas(m, z, grade):
    g = gj.GearGeometry(module=m, teeth=(z, z + 7), face_width=0.02)
    tol = pitch_tolerances(g, grade)
    d, mm = m * z * 1e3, m * 1e3
    step = math.sqrt(2) ** (grade - 5)
    fp = (0.001 * d + 0.4 * mm + 5) * step
    Fp = (0.002 * d + 0.55 * math.sqrt(d) + 0.7 * mm + 12) * step
    # the standard's rounding: whole µm above 10 µm, 0.5 µm from 5 to 10, 0.1 µm below 5
    for got, raw in ((tol["f_pT"], fp), (tol["F_pT"], Fp)):
        unit = 1.0 if raw > 10 else (0.5 if raw >= 5 else 0.1)
        assert abs(got * 1e6 - raw) <= unit / 2 + 1e-9
        assert abs(got * 1e6 / unit - round(got * 1e6 / unit)) < 1e-9


def test_pitch_tolerances_published_value():
    # grade 5, m = 2 mm, d = 42 mm: f_pT = (0.042 + 0.8 + 5) = 5.842 -> 6.0 µm (rounded to 0.5)
    g = gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02)
    assert pitch_tolerances(g, 5)["f_pT"] == pytest.approx(6.0e-6)
    # F_pT = 0.084 + 0.55 * sqrt(42) + 1.4 + 12 = 17.05 -> 17 µm
    assert pitch_tolerances(g, 5)["F_pT"] == pytest.approx(17e-6)


def test_deviation_sets_respect_their_tolerances():
    g = gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02)
    for grade in (4, 6, 8):
        tol = pitch_tolerances(g, grade, gear=1)
        for seed in range(20):
            e = pitch_from_grade(g, grade, gear=1, seed=seed) / math.cos(g.alpha)
            assert len(e) == 26
            fp = np.diff(np.concatenate([e, e[:1]]))
            assert np.max(np.abs(fp)) <= tol["f_pT"] and np.ptp(e) <= tol["F_pT"]
    # a finer class: smaller deviations
    fine = np.ptp(pitch_from_grade(g, 3, seed=1))
    coarse = np.ptp(pitch_from_grade(g, 9, seed=1))
    assert fine < coarse
    with pytest.raises(ValueError, match="grade must be an ISO 1328-1:2013 flank tolerance class"):
        pitch_tolerances(g, 12)
    with pytest.raises(ValueError, match="ISO 1328-1:2013 covers 0.5 <= module"):
        pitch_tolerances(gj.GearGeometry(module=0.3e-3, teeth=(21, 26), face_width=0.01), 5)


def test_gear_pair_from_geometry_runs_through_the_analyses(tmp_path):
    g = gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02,
                        thickness_allowance=(20e-6, 20e-6), bore=(0.01, 0.012))
    pair = gj.GearPair.from_geometry(g, torque=40.0, speed=1000.0, damping_ratio=0.05)
    t, k, _ = mesh_stiffness_waveform(g)
    assert pair.k0 == pytest.approx(k.mean(), rel=1e-12)
    assert pair.m_eq == pytest.approx(g.m_eq, rel=1e-15)
    assert pair.backlash == pytest.approx(g.normal_backlash, rel=1e-15)
    assert pair.Fm == pytest.approx(40.0 / g.base_radius[0], rel=1e-15)
    assert pair.omega_m == pytest.approx(21 * 1000.0) and pair.r == 1
    # the drawing is recorded, in the JSON too; a field it determines drops it
    back = gj.GearPair.from_json(pair.to_json(tmp_path / "pair.json"))
    assert gj.GearGeometry.from_json(back.geometry) == g
    assert (pair.replace(zeta=0.08).geometry == pair.geometry
            and pair.replace(k0=1e8).geometry is None)
    graded = gj.GearPair.from_geometry(g, torque=40.0, speed=1000.0, grade=6)
    assert graded.r == 546 and np.ptp(graded.delta_p) > 0
    with pytest.raises(ValueError, match="no backlash"):
        gj.GearPair.from_geometry(gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02),
                                  torque=40.0, speed=1000.0)
    # its model through the existing tools: a diagram over Ω and a small basin map
    m = pair.nondim()
    ds = gj.bifurcation(m, "Omega", [1.2, 1.6, 2.0], ics=4, n_transient=200, n_keep=16,
                        lyapunov=False)
    assert ds.sizes["Omega"] == 3 and np.all(np.isfinite(ds["x"].values[..., 0]))
    bs = gj.basins(m.replace(Omega=1.6), x=(-1.0, 3.0, 10), v=(-1.5, 1.5, 8), batch=256,
                   max_meshes=600)
    assert bs["fraction"].sum() + bs.attrs["unresolved_fraction"] + bs.attrs["diverged_fraction"] \
        == pytest.approx(1.0)
    assert bs.attrs["unresolved_fraction"] < 0.5


def test_loaded_transmission_error_and_tip_relief():
    from gearjax._core.geometry import loaded_transmission_error, tooth_compliance

    g = gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02, bore=(0.01, 0.012),
                        thickness_allowance=(2e-5, 2e-5))
    F = 2000.0
    t, k, pairs = mesh_stiffness_waveform(g)
    _, d0 = loaded_transmission_error(g, F)
    np.testing.assert_allclose(d0, F / k, rtol=1e-12)  # unmodified involutes: springs in parallel
    Ca, La = 6e-6, (g.contact_ratio - 1) * g.base_pitch
    _, d = loaded_transmission_error(g, F, (Ca, La))
    assert np.all(np.isfinite(d)) and np.ptp(d) < np.ptp(d0)  # relief smooths the hand-over
    # the force balance, solved independently by bisection at a few phases
    line = g.working_center_distance * math.sin(g.working_pressure_angle)
    start = line - math.sqrt(g.tip_radius[1] ** 2 - g.base_radius[1] ** 2)
    end = math.sqrt(g.tip_radius[0] ** 2 - g.base_radius[0] ** 2)
    hertz = 4 * (1 - g.poisson ** 2) / math.pi
    for i in (0, 100, 300, 700, 1000):
        springs = []
        for j in range(3):
            rho = start + (t[i] + j) * g.base_pitch
            if rho <= end:
                c = hertz + tooth_compliance(g, 0, rho)[0] + tooth_compliance(g, 1, line - rho)[0]
                e = Ca * (min(max((rho - (end - La)) / La, 0), 1)
                          + min(max((start + La - rho) / La, 0), 1))
                springs.append((g.youngs_modulus * g.face_width / c, e))
        lo, hi = 0.0, 1e-3
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            load = sum(kj * max(0.0, mid - ej) for kj, ej in springs)
            lo, hi = (mid, hi) if load < F else (lo, mid)
        assert d[i] == pytest.approx(0.5 * (lo + hi), rel=1e-9)
    pair = gj.GearPair.from_geometry(g, torque=40.0, speed=1000.0, tip_relief=(Ca, La))
    assert len(pair.te_harmonics) == len(pair.stiffness_harmonics) and pair.te_harmonics.max() > 0
    assert len(gj.GearPair.from_geometry(g, torque=40.0, speed=1000.0).te_harmonics) == 0
    with pytest.raises(ValueError, match="tip_relief must have a depth"):
        loaded_transmission_error(g, F, (1e-6, 1.0))


def test_grade_statistics_r_and_tolerances_over_sets():
    g = gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02)
    L = math.lcm(21, 26)
    exact = gj.pitch.grade_statistics(g, 6, n_sets=8)
    # independent per-tooth deviations: the pattern closes only after lcm(z1, z2) meshes
    assert np.all(exact["r"] == L)
    assert np.all(exact["f_p"] <= exact["f_pT"]) and np.all(exact["F_p"] <= exact["F_pT"])
    # the sets are the ones from_grade draws (seeds 2j, 2j+1) and the RMS is of their δ_k
    dp, dg = gj.pitch.from_grade(g, 6, 0, seed=6), gj.pitch.from_grade(g, 6, 1, seed=7)
    d = np.asarray(gj.mesh_errors(dp, dg, L))
    assert exact["rms"][3] == pytest.approx(np.sqrt(np.mean(d**2)), rel=1e-12)
    assert exact["F_p"][3, 1] == pytest.approx(np.ptp(dg), rel=1e-12)
    # a resolution above the wheel's deviations (and below the pinion's): r = z1
    s = gj.pitch.grade_statistics(g, 6, n_sets=1, seed=3)
    res = 1.01 * s["F_p"][0, 1]
    got = gj.pitch.grade_statistics(g, 6, n_sets=1, seed=3, resolution=res)["r"][0]
    assert 21 % got == 0  # shifting by z1 moves δ_k by the wheel's deviations only
    # finer classes: smaller deviations, and at a fixed resolution a shorter effective r
    rms = [gj.pitch.grade_statistics(g, A, n_sets=10)["rms"].mean() for A in (3, 6, 9)]
    assert rms[0] < rms[1] < rms[2]
    short = [np.mean(gj.pitch.grade_statistics(g, A, n_sets=20, resolution=1e-6)["r"] < L)
             for A in (1, 6)]
    assert short[0] > short[1] == 0
    with pytest.raises(ValueError, match="n_sets must be an integer >= 1"):
        gj.pitch.grade_statistics(g, 6, n_sets=0)
    with pytest.raises(ValueError, match="resolution must be >= 0"):
        gj.pitch.grade_statistics(g, 6, resolution=-1e-6)



# ---------------------------------------------------------------------------------------
# Undercut by the standards' rule (issue 34): refused beyond the practical limit, warned
# between it and the theoretical one, the involute from the undercut form circle
# ---------------------------------------------------------------------------------------
import warnings  # noqa: E402

from scipy.optimize import brentq, minimize_scalar  # noqa: E402

A20 = math.radians(20.0)


def _flank_angle(m, z, x, alpha, R):
    """Textbook involute flank in polar form: its angle from the tooth's centre line at
    radius R, s/(2r) + inv α − inv α_R with the reference thickness s = π m/2 + 2 x m tan α."""
    r = m * z / 2
    s = math.pi * m / 2 + 2 * x * m * math.tan(alpha)
    return s / (2 * r) + inv(alpha) - inv(math.acos(r * math.cos(alpha) / R))


def _trochoid_form_radius(m, z, x, alpha, h_tip):
    """The undercut limit point of a gear cut by a sharp-cornered rack (corner h_tip m below
    the datum line): the highest intersection of the corner's trochoid, in the gear's polar
    coordinates R(φ) = √((e − r φ)² + (r − h)²), θ(φ) = φ + atan((e − r φ)/(r − h)) with
    h = m (h_tip − x) and e = s/2 + h tan α, with the involute flank (Buckingham's form;
    roots by brentq)."""
    r = m * z / 2
    rb = r * math.cos(alpha)
    s = math.pi * m / 2 + 2 * x * m * math.tan(alpha)
    h = m * (h_tip - x)
    e = s / 2 + h * math.tan(alpha)
    R_t = lambda p: math.hypot(e - r * p, r - h)  # noqa: E731
    gap = lambda p: (math.atan2(e - r * p, r - h) + p  # noqa: E731
                     - _flank_angle(m, z, x, alpha, R_t(p)))
    ps = np.linspace(e / r, (e + math.sqrt(r * r - (r - h) ** 2)) / r, 4001)
    on = [R_t(p) > rb for p in ps]
    vals = [gap(p) if o else np.nan for p, o in zip(ps, on)]
    roots = [brentq(gap, ps[i], ps[i + 1], xtol=1e-16) for i in range(len(ps) - 1)
             if on[i] and on[i + 1] and np.sign(vals[i]) != np.sign(vals[i + 1])]
    return max(R_t(p) for p in roots)


def _swept_form_radius(m, z, x, alpha, h_tip, rho_tip):
    """The form circle by brute force: the highest point of the involute flank that the
    generating rack (straight flank, tip line h_tip m below the datum, tip round of radius
    rho_tip m) enters at some roll angle φ, found by the rack body's signed distance
    minimised over a dense φ grid (and refined), then bisection on the radius."""
    r = m * z / 2
    rb = r * math.cos(alpha)
    s = math.pi * m / 2 + 2 * x * m * math.tan(alpha)
    h, rho = m * (h_tip - x), rho_tip * m
    nu = np.array([math.cos(alpha), math.sin(alpha)])  # the rack flank's normal, into the rack
    y1 = r - h + rho  # the tip line moved in by rho: the rack body is the wedge's rho-hull
    apex_x = s / 2 + (rho - (y1 - r) * nu[1]) / nu[0]

    def excess(q):  # signed distance of points q to the wedge, less rho (< 0: inside the rack)
        a = rho - ((q[..., 0] - s / 2) * nu[0] + (q[..., 1] - r) * nu[1])
        b = y1 - q[..., 1]
        d = np.hypot(q[..., 0] - apex_x, q[..., 1] - y1)
        on_flank = (y1 - (q + a[..., None] * nu)[..., 1]) <= 0
        qy = np.maximum(q[..., 1], y1)
        on_tip = (rho - ((q[..., 0] - s / 2) * nu[0] + (qy - r) * nu[1])) <= 0
        d = np.where((a > 0) & on_flank, np.minimum(d, a), d)
        d = np.where((b > 0) & on_tip, np.minimum(d, b), d)
        return np.where((a <= 0) & (b <= 0), np.maximum(a, b), d) - rho

    def depth(R):
        th = _flank_angle(m, z, x, alpha, R)

        def f(p):  # the flank point at roll angle p, in the rack's frame
            p = np.asarray(p, float)
            return excess(np.stack([R * np.sin(th - p) + r * p, R * np.cos(th - p)], -1))

        ps = np.linspace(-0.2, alpha + 1.0, 24001)
        v = f(ps)
        j = int(np.argmin(v))
        res = minimize_scalar(lambda p: float(f(p)), bounds=(ps[max(j - 1, 0)], ps[j + 1]),
                              method="bounded", options=dict(xatol=1e-15))
        return min(v[j], res.fun)

    tol = 1e-10 * m  # above the form circle the flank touches the involute: depth 0 to round-off
    lo, hi = rb * (1 + 1e-14), rb * 1.01
    assert depth(lo) < -tol and depth(hi) > -tol
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if depth(mid) < -tol else (lo, mid)
    return 0.5 * (lo + hi)


def _limits(z, alpha=A20, hf=1.25, rho=0.38):
    """(x_pr, x_th) by hand: the rack's flank end h = h_f − ρ (1 − sin α), the theoretical
    limit h − z sin²α/2 and the practical one with z′ = 14 (Niemann/Roloff-Matek at 20°)."""
    s2 = math.sin(alpha) ** 2
    h = hf - rho * (1 - math.sin(alpha))
    return (14 - z) * s2 / 2, h - z * s2 / 2


def test_standard_17_tooth_pinion_is_accepted_with_an_undercut_warning():
    x_pr, x_th = _limits(17)
    # the textbook's rounded (14 − z)/17 and 1 − z/17 to their two printed digits
    assert round(x_pr, 2) == round((14 - 17) / 17, 2) and round(x_th, 2) == round(1 - 17 / 17.1, 2)
    with pytest.warns(gj.UndercutWarning, match=(
            rf"gear 0 \(z = 17, profile_shift\[0\] = 0\.0\) is undercut.*theoretical limit .* = "
            rf"{x_th:.4f} .*practical limit {x_pr:.4f}")):
        g = gj.GearGeometry(module=4e-3, teeth=(17, 23), face_width=20e-3)
    assert g.undercut == (True, False)
    assert g.undercut_limits[0] == pytest.approx((x_pr, x_th), abs=1e-15)
    # the practical limiting number of teeth at 20°: 14 teeth at x = 0 pass (warned), 13 not
    with pytest.warns(gj.UndercutWarning, match=r"z = 14"):
        gj.GearGeometry(module=4e-3, teeth=(14, 23), face_width=20e-3)
    with pytest.raises(ValueError, match=r"profile_shift\[0\] = 0\.0 undercuts gear 0 \(z = 13\)"):
        gj.GearGeometry(module=4e-3, teeth=(13, 23), face_width=20e-3)
    # pairs within the theoretical limit warn of nothing
    with warnings.catch_warnings():
        warnings.simplefilter("error", gj.UndercutWarning)
        for teeth, x in (((18, 23), (0.0, 0.0)), ((21, 26), (0.0, 0.0)),
                         ((17, 23), (x_th + 1e-4, 0.0)),
                         ((12, 24), (0.6, 0.36)), ((14, 23), (_limits(14)[1], 0.0))):
            g = gj.GearGeometry(module=4e-3, teeth=teeth, face_width=20e-3, profile_shift=x)
            assert g.undercut == (False, False)
            assert g.form_radius[0] >= g.base_radius[0]


def test_pinion_beyond_the_practical_limit_is_refused_by_name():
    x_pr, x_th = _limits(12)
    with pytest.raises(ValueError, match=(
            rf"profile_shift\[0\] = 0\.0 undercuts gear 0 \(z = 12\) beyond the practical limit: "
            rf"allowed x >= {x_pr:.4f}.*\[{x_pr:.4f}, {x_th:.4f}\)")):
        gj.GearGeometry(module=4e-3, teeth=(12, 23), face_width=20e-3)
    # the wheel is named as gear 1, and the limit itself is accepted (warned)
    with pytest.raises(ValueError, match=r"profile_shift\[1\] = -0\.2 undercuts gear 1 \(z = 16\)"):
        gj.GearGeometry(module=4e-3, teeth=(16, 16), face_width=20e-3, profile_shift=(0.2, -0.2))
    with pytest.warns(gj.UndercutWarning, match=r"gear 0 \(z = 12"):
        gj.GearGeometry(module=4e-3, teeth=(12, 23), face_width=20e-3,
                        profile_shift=(x_pr + 1e-12, 0.0))
    # an undercut pinion closer in than the reference distance (x₁ + x₂ < 0): the wheel's tip
    # goes deeper than the rack went, so a tip below the base circle is interference
    x1 = _limits(40)[1] - 0.01
    with pytest.raises(ValueError, match=r"interference: the tip of gear 1 reaches below the base "
                                         r"circle of gear 0"), pytest.warns(gj.UndercutWarning):
        gj.GearGeometry(module=4e-3, teeth=(40, 60), face_width=20e-3, profile_shift=(x1, 0.0))
    with pytest.warns(gj.UndercutWarning):  # at the reference distance the recess clears it
        gj.GearGeometry(module=4e-3, teeth=(40, 60), face_width=20e-3, profile_shift=(x1, -x1))


@pytest.mark.parametrize("z, x", [(19, 0.0), (18, 0.0), (16, 0.117)])
def test_undercut_form_circle_is_the_textbook_trochoid_intersection(z, x):
    # a sharp-cornered rack (ρ_f = 0: the corner 1.25 m below the datum) undercuts up to
    # z ≈ 21; its limit point is the intersection of the corner's trochoid with the involute
    with pytest.warns(gj.UndercutWarning):
        g = gj.GearGeometry(module=4e-3, teeth=(z, 40), face_width=0.02, root_radius_factor=0.0,
                            profile_shift=(x, 0.0))
    R = _trochoid_form_radius(4e-3, z, x, A20, 1.25)
    assert R > g.base_radius[0]
    assert g.form_radius[0] == pytest.approx(R, rel=1e-12)


@pytest.mark.parametrize("z, x", [(14, 0.0), (15, 0.0), (17, 0.0), (12, 0.117)])
def test_undercut_form_circle_of_the_rounded_rack_against_the_swept_rack(z, x):
    with pytest.warns(gj.UndercutWarning):
        g = gj.GearGeometry(module=4e-3, teeth=(z, 40), face_width=0.02, profile_shift=(x, 0.0))
    R = _swept_form_radius(4e-3, z, x, A20, 1.25, 0.38)
    # the brute force resolves the radius to its depth tolerance over a shallow crossing of
    # the involute and the cut: within 1e-6 m·module (4 nm here)
    assert abs(g.form_radius[0] - R) < 1e-6 * 4e-3
    assert g.form_radius[0] > g.base_radius[0]


def test_undercut_form_circle_is_continuous_at_the_theoretical_limit():
    # just below the limit the flank end passes the interference point by the roll distance
    # d m / sin α (d = x_th − x), and the form point's roll distance tends to half of it:
    # no jump where the bisection hands over to that limit (2e-4 r_b), the base circle at d = 0
    for z in (16, 17):
        x_th = _limits(z)[1]
        ds = np.array([3e-3, 1e-3, 7e-4, 5e-4, 3e-4, 1e-4])  # smaller: √(r_Ff² − r_b²) loses digits
        ratios = []
        for d in ds:
            with pytest.warns(gj.UndercutWarning):
                g = gj.GearGeometry(module=4e-3, teeth=(z, 60), face_width=0.02,
                                    profile_shift=(x_th - d, 0.0))
            roll = math.sqrt(g.form_radius[0] ** 2 - g.base_radius[0] ** 2)
            ratios.append(roll / (d * 4e-3 / math.sin(A20)))
        # the departure from 1/2 vanishes with d, linearly (0.18 d at 20°): no step anywhere
        assert np.all(np.abs(np.array(ratios) - 0.5) < 0.25 * ds + 1e-5), ratios
        g = gj.GearGeometry(module=4e-3, teeth=(z, 60), face_width=0.02, profile_shift=(x_th, 0.0))
        assert g.form_radius[0] == pytest.approx(g.base_radius[0], rel=1e-15)


def _eps_by_hand(g, R_form1):
    """ε_α from the lengths along the line of action: the pinion's part from the undercut
    point (or the wheel's tip, if higher) to the pinion's tip, over p_b = π m cos α."""
    rb1, rb2 = g.base_radius
    ra1, ra2 = g.tip_radius
    line = g.working_center_distance * math.sin(g.working_pressure_angle)
    start = max(line - math.sqrt(ra2 ** 2 - rb2 ** 2), math.sqrt(R_form1 ** 2 - rb1 ** 2))
    return ((math.sqrt(ra1 ** 2 - rb1 ** 2) - start) / (math.pi * g.module * math.cos(g.alpha)),
            start)


def test_contact_ratio_of_an_undercut_pinion_starts_at_its_form_circle():
    # sharp-cornered rack, 18/200 at x = 0: the wheel's tip reaches below the pinion's
    # undercut point, so the active profile starts at the form circle (ISO 21771's g_α from
    # the start of active profile at d_Ff)
    with pytest.warns(gj.UndercutWarning):
        g = gj.GearGeometry(module=4e-3, teeth=(18, 200), face_width=0.02, root_radius_factor=0.0)
    eps, start = _eps_by_hand(g, _trochoid_form_radius(4e-3, 18, 0.0, A20, 1.25))
    line = g.working_center_distance * math.sin(g.working_pressure_angle)
    assert start > line - math.sqrt(g.tip_radius[1] ** 2 - g.base_radius[1] ** 2)  # truncated
    assert g.contact_ratio == pytest.approx(eps, rel=1e-12)
    # the standard 14/40 pair (rounded rack) at the practical limit: against the swept rack
    with pytest.warns(gj.UndercutWarning):
        g = gj.GearGeometry(module=4e-3, teeth=(14, 40), face_width=0.02)
    eps, _ = _eps_by_hand(g, _swept_form_radius(4e-3, 14, 0.0, A20, 1.25, 0.38))
    # the brute-force form radius's 1e-6 m·module, through dρ = R dR / ρ: below 1e-4 in ε
    assert abs(g.contact_ratio - eps) < 1e-4 and eps < 1.46
    # the stiffness waveform integrates over that path: double contact for ε_α − 1 of a cycle
    t, k, pairs = mesh_stiffness_waveform(g, n=2048)
    assert abs(np.mean(pairs == 2) - (eps - 1)) <= 1.0 / len(t) + 1e-4


def test_mesh_stiffness_is_continuous_across_the_theoretical_limit():
    # x = 0 pinions of 15 to 19 teeth on a 40-tooth wheel: 15-17 are undercut (17.1 is the
    # theoretical limit), 15 so far that the wheel's tip reaches below its form circle
    rows = []
    for z in range(15, 20):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", gj.UndercutWarning)
            g = gj.GearGeometry(module=4e-3, teeth=(z, 40), face_width=0.02)
        t, k, pairs = mesh_stiffness_waveform(g, n=1024)
        assert np.all(np.isfinite(k)) and np.all(k > 0)
        eps = _eps_by_hand(g, g.form_radius[0] if g.undercut[0] else g.base_radius[0])[0]
        rows.append((k.mean(), eps, k[pairs == 1].min(), k[pairs == 2].max()))
    k0, eps, k_single, k_double = map(np.array, zip(*rows))
    # the single- and the double-contact stiffness grow smoothly with z: increasing, each
    # step smaller than the last (no step at the limit between 17 and 18)
    for series in (k_single, k_double):
        steps = np.diff(series)
        assert np.all(steps > 0) and np.all(np.diff(steps) < 0)
    # the mean stiffness per unit contact ratio (the mean single-pair stiffness along the
    # path) changes by under 1 % while the mean itself drops where the involute is shorter
    per_eps = k0 / eps
    assert np.ptp(per_eps) / per_eps.mean() < 0.01
    assert (k0[1] - k0[0]) / k0[0] > 3 * np.ptp(per_eps) / per_eps.mean()
