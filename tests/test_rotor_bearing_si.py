"""The SI rotor–bearing pair (MODEL.md §8.1): the nondimensional values from their definitions
(μ_i = m_i/m_eq, γ_i = k_i/k_0, β_i = b_i/b, c_i = 2 ζ_i sqrt(m_i k_i)), computed here from the
SI numbers; the static equilibrium in SI; round trips (nondim, replace, JSON); bad input."""

import json
import math
import re

import numpy as np
import pytest

import gearjax as gj
import gearjax.internal as gi
from gearjax._core.bearings import Bearing, RotorBearingPair
from gearjax._core.rotorbearing import RotorBearing

# a pair away from the seed values, so that no scale is 1
M_EQ, K0, BACKLASH, FM = 2.3, 3.1e8, 30e-6, 450.0
PB = dict(mass=0.7, stiffness=4.2e8, damping_ratio=0.03, clearance=7e-6)
GB = dict(mass=1.9, stiffness=1.3e8, damping_ratio=0.08, clearance=0.0)


@pytest.fixture(scope="module")
def rbp():
    pair = gj.GearPair(m_eq=M_EQ, k0=K0, backlash=BACKLASH, Fm=FM, omega_m=1.3e4)
    return RotorBearingPair(pair, Bearing(**PB), Bearing(**GB))


def test_defaults_are_the_seed_bearings():
    b = Bearing()
    assert (b.mass, b.stiffness, b.damping_ratio, b.clearance) == (0.5, 2e8, 0.05, 5e-6)
    rb = RotorBearingPair().nondim()
    seed = gj.GearPair()
    half = seed.backlash / 2
    want = dict(mu_p=0.5 / seed.m_eq, mu_g=0.5 / seed.m_eq, gamma_p=2e8 / seed.k0,
                gamma_g=2e8 / seed.k0, zeta_p=0.05, zeta_g=0.05, beta_p=5e-6 / half,
                beta_g=5e-6 / half)
    assert rb.bearing_values() == pytest.approx(want, rel=1e-15)
    assert rb.bearing_values() == pytest.approx(
        dict(mu_p=0.5, mu_g=0.5, gamma_p=2.0, gamma_g=2.0, zeta_p=0.05, zeta_g=0.05,
             beta_p=0.5, beta_g=0.5), rel=1e-15)


def test_nondim_values_from_the_definitions(rbp):
    rb = rbp.nondim()
    assert isinstance(rb, RotorBearing)
    half = BACKLASH / 2
    want = dict(mu_p=PB["mass"] / M_EQ, mu_g=GB["mass"] / M_EQ,
                gamma_p=PB["stiffness"] / K0, gamma_g=GB["stiffness"] / K0,
                zeta_p=PB["damping_ratio"], zeta_g=GB["damping_ratio"],
                beta_p=PB["clearance"] / half, beta_g=0.0)
    assert rb.bearing_values() == pytest.approx(want, rel=1e-14)
    # the mesh is the pair's own §2 model
    mesh = rbp.pair.nondim()
    for name in ("Omega", "zeta", "Fm", "b", "k0", "m_eq"):
        assert float(getattr(rb.mesh, name)) == float(getattr(mesh, name))
    assert float(rb.mesh.Fm) == pytest.approx(FM / (K0 * half), rel=1e-14)
    assert rbp.omega_n == pytest.approx(math.sqrt(K0 / M_EQ), rel=1e-15)
    assert rbp.r == rbp.pair.r == 546


def test_damping_and_statics_agree_with_the_si_equations(rbp):
    """c_i y' over k0 b with d/dt = ω_n d/dτ is c_i / sqrt(k0 m_eq) ȳ': the SI damping
    coefficient and §8.1's 2 ζ_i sqrt(μ_i γ_i) are the same term. In SI the closed bearings
    sit at y_p = −b_p − F_m/k_p, y_g = b_g + F_m/k_g (k_i y − k_i b_i = ∓F_m)."""
    rb = rbp.nondim()
    c = [2 * d["damping_ratio"] * math.sqrt(d["mass"] * d["stiffness"]) for d in (PB, GB)]
    assert [rbp.pinion_bearing.damping, rbp.gear_bearing.damping] == pytest.approx(c, rel=1e-15)
    cbar = [float(x) for x in rb.bearing_damping()]
    assert cbar == pytest.approx([ci / math.sqrt(K0 * M_EQ) for ci in c], rel=1e-14)
    assert rbp.pinion_bearing.natural_frequency == pytest.approx(
        math.sqrt(PB["stiffness"] / PB["mass"]), rel=1e-15)
    y = np.asarray(rb.static_state()) * BACKLASH / 2
    assert y[1] == pytest.approx(-PB["clearance"] - FM / PB["stiffness"], rel=1e-13)
    assert y[2] == pytest.approx(GB["clearance"] + FM / GB["stiffness"], rel=1e-13)


def _same(a: RotorBearingPair, b: RotorBearingPair):
    da, db = a.to_dict(), b.to_dict()
    assert da.keys() == db.keys()
    for side in ("pinion_bearing", "gear_bearing"):
        assert da[side] == pytest.approx(db[side], rel=1e-14, abs=0)
    assert da["pair"].keys() == db["pair"].keys()
    for k, val in da["pair"].items():
        if k == "geometry":
            assert val == db["pair"][k]
        else:
            np.testing.assert_allclose(val, db["pair"][k], rtol=1e-14, atol=0)


def test_nondim_round_trip(rbp):
    back = RotorBearingPair.from_nondim(rbp.nondim())
    _same(back, rbp)
    with pytest.raises(ValueError, match="model must be a RotorBearing, got Model"):
        RotorBearingPair.from_nondim(rbp.pair.nondim())


def test_json_round_trips(rbp, tmp_path):
    text = rbp.to_json(tmp_path / "rb.json")
    data = json.loads(text)
    assert data["gearjax"] == "RotorBearingPair" and data["units"] == "SI"
    assert data["pinion_bearing"] == PB and data["gear_bearing"] == GB
    _same(RotorBearingPair.from_json(text), rbp)
    _same(RotorBearingPair.from_json(tmp_path / "rb.json"), rbp)
    _same(RotorBearingPair.from_json(str(tmp_path / "rb.json")), rbp)
    # by hand: any subset, the others take their defaults
    part = RotorBearingPair.from_json('{"pinion_bearing": {"clearance": 2e-6}, '
                                      '"pair": {"zeta": 0.07}}')
    assert part.pinion_bearing.clearance == 2e-6 and part.pinion_bearing.mass == 0.5
    assert part.gear_bearing.to_dict() == Bearing().to_dict() and part.pair.zeta == 0.07
    assert Bearing.from_dict(Bearing(**PB).to_dict()).to_dict() == PB


def test_replace(rbp):
    r = rbp.replace(gear_bearing=rbp.gear_bearing.replace(clearance=3e-6), omega_m=2e4)
    assert r.gear_bearing.clearance == 3e-6 and r.gear_bearing.mass == GB["mass"]
    assert r.pair.omega_m == 2e4 and r.pair.k0 == K0
    assert float(r.nondim().beta_g) == pytest.approx(3e-6 / (BACKLASH / 2), rel=1e-15)
    assert rbp.gear_bearing.clearance == 0.0  # the original is unchanged
    assert rbp.replace(pair=gj.GearPair()).pair.k0 == gj.GearPair().k0
    with pytest.raises(ValueError, match=r"unknown RotorBearingPair field\(s\) \['mass'\]"):
        rbp.replace(mass=1.0)
    with pytest.raises(ValueError, match=r"unknown Bearing field\(s\) \['k'\]"):
        rbp.gear_bearing.replace(k=1.0)
    # a replaced value is checked again: half-backlash 1e-9 m makes b_p/b = 7000
    with pytest.raises(ValueError, match="pinion_bearing.clearance = 7e-06 m is 7000 times"):
        rbp.replace(backlash=2e-9)


def test_from_geometry(tmp_path):
    g = gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02,
                        thickness_allowance=(20e-6, 20e-6))
    pb, gb = Bearing(mass=1.2), Bearing(mass=2.0, clearance=8e-6)
    rbp = RotorBearingPair.from_geometry(g, 40.0, 1000.0, 0.06, pinion_bearing=pb,
                                         gear_bearing=gb, n_harmonics=1)
    ref = gj.GearPair.from_geometry(g, 40.0, 1000.0, 0.06, n_harmonics=1)
    assert rbp.pair.to_dict() == ref.to_dict() and rbp.pair.zeta == 0.06
    rb = rbp.nondim()
    assert float(rb.mu_p) == pytest.approx(1.2 / g.m_eq, rel=1e-14)
    assert float(rb.beta_g) == pytest.approx(8e-6 / (g.normal_backlash / 2), rel=1e-14)
    back = RotorBearingPair.from_json(rbp.to_json(tmp_path / "drawn.json"))
    assert gj.GearGeometry.from_json(back.pair.geometry) == g
    with pytest.raises(TypeError, match="pinion_bearing"):
        RotorBearingPair.from_geometry(g, 40.0, 1000.0, gear_bearing=gb)  # type: ignore


@pytest.mark.parametrize("field, value, message", [
    ("mass", float("nan"), "mass must be finite (no NaN or infinity), got nan"),
    ("mass", -1.0, "mass must be > 0 kg (the moving mass m_i), got -1.0"),
    ("mass", 0.0, "mass must be > 0 kg (the moving mass m_i), got 0.0"),
    ("mass", True, "mass must be a real number or array of reals, got True"),
    ("stiffness", float("inf"), "stiffness must be finite (no NaN or infinity), got inf"),
    ("stiffness", 0, "stiffness must be > 0 N/m (the bearing stiffness k_i), got 0.0"),
    ("stiffness", -2e8, "stiffness must be > 0 N/m (the bearing stiffness k_i), got -200000000.0"),
    ("stiffness", "2e8", "stiffness must be a real number or array of reals, got '2e8'"),
    ("damping_ratio", -0.01, "damping_ratio must be >= 0, got -0.01"),
    ("damping_ratio", float("nan"), "damping_ratio must be finite (no NaN or infinity), got nan"),
    ("clearance", -1e-6, "clearance must be >= 0 m (the radial half-clearance b_i; 0: no "
                         "clearance), got -1e-06"),
    ("clearance", float("inf"), "clearance must be finite (no NaN or infinity), got inf"),
    ("clearance", [5e-6, 5e-6], "clearance must be a scalar, got shape (2,)"),
])
def test_bad_bearing_fields(field, value, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        Bearing(**{field: value})


@pytest.mark.parametrize("value", [50.0, 5.0, 0.05, 1.0000001e-2])
def test_clearance_in_the_wrong_unit_scale(value):
    with pytest.raises(ValueError, match=re.escape(
            f"clearance = {value!r} m is not a plausible bearing half-clearance (allowed: 0 <= "
            "clearance <= 0.01 m): give it in metres, e.g. 50e-6 for 50 μm")):
        Bearing(clearance=value)


def test_clearance_limits_accepted():
    assert Bearing(clearance=0).clearance == 0.0 and Bearing(clearance=1e-2).clearance == 1e-2
    assert float(RotorBearingPair(gear_bearing=Bearing(clearance=0.0)).nondim().beta_g) == 0.0


def test_clearance_absurd_on_the_mesh_scale():
    pair = gj.GearPair(backlash=2e-8)  # b = 1e-8 m
    with pytest.raises(ValueError, match=re.escape(
            "gear_bearing.clearance = 5e-05 m is 5000 times the half-backlash b = 1e-08 m "
            "(β = b_i/b; allowed: <= 1000)")):
        RotorBearingPair(pair, Bearing(clearance=5e-6), Bearing(clearance=5e-5))
    assert float(RotorBearingPair(pair, Bearing(clearance=5e-6),
                                  Bearing(clearance=5e-6)).nondim().beta_p) == pytest.approx(500)


@pytest.mark.parametrize("kw, message", [
    (dict(pair=gj.Model()), "pair must be a gj.GearPair (the mesh, SI), got Model"),
    (dict(pinion_bearing=dict(mass=1.0)), "pinion_bearing must be a gj.Bearing, got dict"),
    (dict(gear_bearing=0.5), "gear_bearing must be a gj.Bearing, got float"),
])
def test_bad_pair_fields(kw, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        RotorBearingPair(**kw)


@pytest.mark.parametrize("text, message", [
    ("not-a-file.json", "from_json: 'not-a-file.json' is neither JSON text nor an existing file"),
    ("{not json", "from_json: not valid JSON"),
    ('{"gearjax": "GearPair"}', "from_json: expected a RotorBearingPair in SI units, got "
                                "'GearPair' in 'SI'"),
    ('{"bearing": {}}', "from_json: unknown RotorBearingPair field(s) ['bearing']"),
    ('{"pair": 3}', "from_json: pair must be a JSON object of GearPair fields, got int"),
    ('{"pair": {"k": 1}}', "from_json: unknown GearPair field(s) ['k']"),
    ('{"gear_bearing": {"clearance": 20}}', "clearance = 20.0 m is not a plausible bearing"),
    ('{"gear_bearing": {"m": 1}}', "unknown Bearing field(s) ['m']"),
    ('{"gear_bearing": [1]}', "a Bearing is a JSON object of its fields"),
])
def test_bad_json(text, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        RotorBearingPair.from_json(text)


# -- the SI pair's parameter names (the analyses' one parameter mechanism) --------------------
def test_si_pair_names_its_parameters_in_si_units():
    pr = gj.presets.rotor_bearing("bearing_clearance")
    names = gj.parameter_names(pr)
    assert "omega_m" in names and "gear_bearing.clearance" in names
    # a speed: Ω = ω_m / sqrt(k0/m_eq), the bearings' ratios unchanged
    a = gj.with_parameter(pr, "omega_m", 1.5e4)
    assert float(a.mesh.Omega) == pytest.approx(1.5e4 / np.sqrt(pr.pair.k0 / pr.pair.m_eq))
    assert float(a.gamma_p) == pytest.approx(pr.pinion_bearing.stiffness / pr.pair.k0)
    # a scale: k0 changes every γ_i = k_i/k0 and Ω = ω_m sqrt(m_eq/k0)
    b = gj.with_parameter(pr, "k0", 4e8)
    assert float(b.gamma_g) == pytest.approx(pr.gear_bearing.stiffness / 4e8)
    assert float(b.mesh.Omega) == pytest.approx(pr.pair.omega_m * np.sqrt(pr.pair.m_eq / 4e8))
    # a bearing field: β_g = b_g / (backlash / 2)
    c = gj.with_parameter(pr, "gear_bearing.clearance", 2e-6)
    assert float(c.beta_g) == pytest.approx(2e-6 / (pr.pair.backlash / 2))
    assert gi.naming(pr).parameter_unit("pinion_bearing.stiffness") == "N/m"
    with pytest.raises(ValueError, match=r"unknown param 'Omega' for a RotorBearingPair \(a "
                                         r"nondimensional name"):
        gj.with_parameter(pr, "Omega", 1.0)
