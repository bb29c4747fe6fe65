"""Transmission-error records (the data side of identification, MODEL.md §5)."""

import math

import numpy as np
import pytest

import gearjax as gj


def _quiet_pair(**kw):
    # no stiffness fluctuation, no errors: the pair rests at its static deflection
    base = dict(stiffness_harmonics=(0.0,), delta_p=gj.pitch.zero(21), delta_g=gj.pitch.zero(26))
    base.update(kw)
    return gj.GearPair(**base)


def test_synthetic_record_static_deflection_and_te_exact():
    pair = _quiet_pair()
    m = pair.nondim()
    y0 = np.array([float(m.Fm) + 1.0, 0.0])  # x̄ = F̄ + 1 in forward contact: equilibrium
    rec = gj.synthetic_record(pair, y0, 4, 16)
    x_static = pair.Fm / pair.k0 + pair.backlash / 2  # m: F_m/k0 plus half the backlash b
    np.testing.assert_allclose(rec.values, x_static, rtol=1e-12)
    assert len(rec) == 64 and rec.quantity == "dte" and rec.first_mesh == 0
    np.testing.assert_allclose(rec.t[1] - rec.t[0], 2 * math.pi / pair.omega_m / 16, rtol=1e-12)
    assert rec.n_meshes == pytest.approx(4.0) and rec.samples_per_mesh == pytest.approx(16.0)
    # TE = DTE + e(t), e(t) = e1 cos(ω_m t + ψ1) with t = 0 at the start of mesh 0
    pair = _quiet_pair(te_harmonics=(2e-6,), te_phases=(0.3,))
    m = pair.nondim()
    y0 = np.array([float(m.Fm) + 1.0, 0.0])
    dte = gj.synthetic_record(pair, y0, 3, 20)
    te = gj.synthetic_record(pair, y0, 3, 20, quantity="te")
    np.testing.assert_allclose(te.values - dte.values, 2e-6 * np.cos(pair.omega_m * te.t + 0.3),
                               atol=1e-18)
    noisy = gj.synthetic_record(pair, y0, 3, 20, noise=1e-7, seed=1)
    r = noisy.values - dte.values
    assert 0.5e-7 < r.std() < 2e-7 and np.array_equal(
        noisy.values, gj.synthetic_record(pair, y0, 3, 20, noise=1e-7, seed=1).values)


def test_load_csv_and_npz(tmp_path):
    w = 1e4
    t = np.arange(200) * (2 * math.pi / w / 50)
    x = 3.0 + np.sin(w * t)
    csv = tmp_path / "rec.csv"
    csv.write_text("# a test record\nt,dte[um]\n"
                   + "\n".join(f"{a:.17g},{b:.17g}" for a, b in zip(t, x)))
    rec = gj.load_record(csv, omega_m=w)
    np.testing.assert_allclose(rec.values, x * 1e-6, rtol=1e-15)
    assert rec.quantity == "dte" and rec.n_meshes == pytest.approx(4.0)
    npz = tmp_path / "rec.npz"
    np.savez(npz, t=t, te=x * 1e-6, unit="m")
    rec2 = gj.load_record(npz, omega_m=w, first_mesh=None)
    assert rec2.quantity == "te" and rec2.first_mesh is None
    np.testing.assert_allclose(rec2.values, rec.values)
    with pytest.raises(ValueError, match="unit='m' but"):
        gj.load_record(csv, omega_m=w, unit="m")
    (tmp_path / "bad.csv").write_text("time,x\n0,1\n")
    with pytest.raises(ValueError, match="header must name a column 't'"):
        gj.load_record(tmp_path / "bad.csv", omega_m=w)
    (tmp_path / "rec.json").write_text("{}")
    with pytest.raises(ValueError, match=".csv or .npz"):
        gj.load_record(tmp_path / "rec.json", omega_m=w)


T = np.arange(100) * 1e-5  # 100 samples of 10 μs: 1 ms, 1.6 meshes at 1e4 rad/s


@pytest.mark.parametrize("kw, match", [
    (dict(t=T[::-1]), "increasing"),
    (dict(t=np.concatenate([T[:50], T[50:] + 3e-6])), "uniformly spaced"),
    (dict(values=np.where(np.arange(100) == 7, np.nan, 1.0)), r"values must be finite: sample 7"),
    (dict(values=np.ones(99)), "same length"),
    (dict(omega_m=1e4), "at least two meshes"),
    (dict(quantity="angle"), "quantity must be"),
    (dict(unit="mm"), "unit must be one of"),
    (dict(first_mesh=-1), "first_mesh"),
    (dict(omega_m=-5.0), "omega_m must be a positive"),
])
def test_bad_records(kw, match):
    args = dict(t=T, values=np.ones(100), omega_m=2e4)
    args.update(kw)
    t, v = args.pop("t"), args.pop("values")
    with pytest.raises(ValueError, match=match):
        gj.TERecord(t, v, **args)


def test_resample_to_whole_samples_per_mesh():
    w = 1e4
    T = 2 * math.pi / w
    t = np.arange(500) * (T / 37.3)  # not a whole number of samples per mesh
    x = 1e-6 * np.sin(w * t) + 2e-6
    rec = gj.TERecord(t, x, omega_m=w)
    new = rec.resample(16)
    assert new.samples_per_mesh == pytest.approx(16.0) and new.t[0] == 0.0
    assert new.t[-1] <= t[-1]
    np.testing.assert_allclose(new.values, 1e-6 * np.sin(w * new.t) + 2e-6, atol=1e-10)
    with pytest.raises(ValueError, match="samples_per_mesh must be an integer >= 2"):
        rec.resample(1)
