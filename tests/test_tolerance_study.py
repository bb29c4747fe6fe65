"""The tolerance study (issue 26): the zero-deviation limit is the perfect pair, the sets are
those of gj.pitch.grade_statistics, the summaries follow the sets, resume, bad input."""

import json

import numpy as np
import pytest

import gearjax as gj
from gearjax._design import tolerance as _tol

G = gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02,
                    thickness_allowance=(20e-6, 20e-6))
# the stiffness's fundamental only (8 substeps per mesh: a fast test); smooth P-1 and P-2
# coexist for the perfect pair at Ω = 1.6, 80 N m
PAIR = gj.GearPair.from_geometry(G, torque=80.0, speed=1.0, n_harmonics=1)
POINT = {"omega_m": 1.6 * PAIR.omega_n}
ICS = np.stack([np.random.default_rng(5).uniform(-2, 4, 32),
                np.random.default_rng(6).uniform(-2, 2, 32)], 1)
KW = dict(ics=ICS)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("tol")
    return gj.tolerance_study(PAIR, ["perfect", 6], 2, POINT, directory=d / "run", **KW), d


def test_zero_deviation_limit_is_the_perfect_pair(study):
    ds, _ = study
    assert ds.attrs["complete"] == 1 and ds["r"].values[0, 0] == 1
    assert not ds["finished"].values[0, 1]  # the perfect class is one set
    pair = PAIR.replace(omega_m=POINT["omega_m"])
    bf = gj.basin_fractions(pair.nondim(), ICS)
    assert {"P-1", "P-2"} <= set(bf["label"].values) \
        and ds["desired_label"].values[0, 0, 0] == "P-1"
    assert ds["n_attractors"].values[0, 0, 0] == bf.sizes["attractor"]
    # the smooth attractor of the perfect pair (if any) and its basin fraction, exactly
    got = ds["basin_stability"].values[0, 0, 0]
    labels = list(bf["label"].values)
    if ds["desired_label"].values[0, 0, 0]:
        a = labels.index(ds["desired_label"].values[0, 0, 0])
        assert got == float(bf["fraction"].values[a])
    else:
        assert got == 0.0


def test_sets_are_the_grade_statistics_sets_and_summaries_follow(study):
    ds, _ = study
    st = gj.pitch.grade_statistics(G, 6, n_sets=2)
    np.testing.assert_array_equal(ds["r"].values[1], st["r"])
    assert np.all(ds["r"].values[1] == 546)
    bs = ds["basin_stability"].values[1, :, 0]
    assert ds["mean_basin_stability"].values[1, 0] == pytest.approx(bs.mean(), rel=1e-12)
    assert ds["mean_basin_stability_error"].values[1, 0] == \
        pytest.approx(bs.std(ddof=1) / np.sqrt(2), rel=1e-12)
    assert ds["worst_set"].values[1, 0] == int(np.argmin(bs))
    assert ds["p_smooth_only"].values[1, 0] == \
        pytest.approx(ds["smooth_only"].values[1, :, 0].mean())
    # one graded set by hand: the same attractors as basin_fractions of that pair
    dp, dg = gj.pitch.from_grade(G, 6, 0, seed=2), gj.pitch.from_grade(G, 6, 1, seed=3)
    pair = PAIR.replace(omega_m=POINT["omega_m"], delta_p=dp, delta_g=dg)
    bf = gj.basin_fractions(pair.nondim(), ICS)
    assert ds["n_attractors"].values[1, 1, 0] == bf.sizes["attractor"]
    tol = json.loads(ds.attrs["tolerances"])["6"]
    assert tol["f_pT"][0] == gj.pitch_tolerances(G, 6)["f_pT"]


def test_resume_and_the_figure(study, monkeypatch, tmp_path):
    ds, d = study
    real = _tol._one_set
    calls = []

    def stop(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(_tol, "_one_set", stop)
    with pytest.warns(UserWarning, match="interrupted: returning the 1 finished sets of 3"):
        part = gj.tolerance_study(PAIR, ["perfect", 6], 2, POINT, directory=tmp_path / "cut", **KW)
    assert part.attrs["complete"] == 0 and part["finished"].values.sum() == 1
    monkeypatch.setattr(_tol, "_one_set", real)
    again = gj.tolerance_study(PAIR, ["perfect", 6], 2, POINT, directory=tmp_path / "cut", **KW)
    for k in ds.data_vars:
        np.testing.assert_array_equal(again[k].values, ds[k].values, err_msg=k)
    import matplotlib

    matplotlib.use("Agg")
    ax = gj.plot.tolerance(ds)
    assert ax.get_xlabel() == "ISO 1328-1 accuracy class"


@pytest.mark.parametrize("args, kw, msg", [
    ((PAIR, [0], 2, POINT), KW, "grades must be ISO 1328-1:2013 flank tolerance classes"),
    ((PAIR, [12], 2, POINT), KW, "grades must be ISO 1328-1:2013"),
    ((PAIR, ["A"], 2, POINT), KW, "grades must be ISO 1328-1:2013"),
    ((PAIR, [6, 6], 2, POINT), KW, "grades must not repeat a class"),
    ((PAIR, [], 2, POINT), KW, "grades is empty"),
    ((PAIR, [6], 0, POINT), KW, "n_sets must be an integer >= 1"),
    ((PAIR, [6], 2, []), KW, "points must be a dict of parameter values"),
    ((PAIR, [6], 2, {"omega_m": np.nan}), KW,
     "points: every entry must be a parameter name and a finite"),
    ((PAIR, [6], 2, {"speed": 1.0}), KW, "unknown param 'speed'"),
    ((G, [6], 2, POINT), dict(ics=ICS), "needs torque and speed"),
    ((G, [6], 2, POINT), dict(ics=ICS, torque=40.0), "needs speed"),
    ((gj.presets.seed(), [6], 2, POINT), {}, "the gj.GearPair has no drawing"),
    (("gears", [6], 2, POINT), {}, "gears must be a gj.GearGeometry"),
    ((PAIR, [6], 2, POINT), dict(KW, thresholds={"x": 1}), "unknown threshold 'x'"),
])
def test_bad_input_is_named(args, kw, msg):
    with pytest.raises((ValueError, TypeError), match=msg):
        gj.tolerance_study(*args, **kw)


def test_a_drawing_gives_the_pair_of_from_geometry():
    pair, geo = _tol._base_pair(G, 40.0, 1.0, 0.05)
    ref = gj.GearPair.from_geometry(G, torque=40.0, speed=1.0)
    assert geo == G and pair.geometry == ref.geometry
    assert pair.k0 == ref.k0 and pair.Fm == ref.Fm and not np.any(pair.delta_p)
    # a pair made from the drawing keeps it, its own deviations dropped
    graded = gj.GearPair.from_geometry(G, torque=40.0, speed=1.0, grade=7)
    p2, g2 = _tol._base_pair(graded, None, None, 0.05)
    assert g2 == G and not np.any(p2.delta_p) and not np.any(p2.delta_g)
