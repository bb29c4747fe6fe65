"""Safe operating zones (issue 26): gj.operating_map against gj.basin_fractions at a point,
the safe mask against its thresholds, a bit-for-bit resume, the coexistence interval against
the folds of gj.continue_orbit, and every bad input."""

import json

import numpy as np
import pytest

import gearjax as gj
from gearjax._design import operating as _op

M = gj.presets.neighboring_p2().nondim()  # r = 21: N-1 and N-2 coexist over the map
ICS = np.stack([np.random.default_rng(3).uniform(-2, 4, 48),
                np.random.default_rng(4).uniform(-2, 2, 48)], 1)
PARAMS = {"Omega": [1.5, 1.6, 1.7, 1.8], "Fm": [0.5, 0.56]}


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("map")
    return gj.operating_map(M, PARAMS, ics=ICS, directory=d / "run"), d


def test_map_structure_and_one_point_equals_basin_fractions(small):
    ds, _ = small
    assert ds.attrs["complete"] == 1 and ds["computed"].values.all()
    assert ds["fate"].shape == (4, 2, 48) and ds.attrs["p1"] == "Omega"
    # N-1 (smooth, in contact) and N-2 (contact loss) coexist somewhere on this map
    labels = set(ds["label"].values.ravel()) - {""}
    assert {"N-1", "N-2"} <= labels and ds["n_attractors"].values.max() >= 2
    for i, om in enumerate(PARAMS["Omega"]):
        for j, F in enumerate(PARAMS["Fm"]):
            bf = gj.basin_fractions(M.replace(Omega=om, Fm=F), ICS)
            fate = ds["fate"].values[i, j]
            # the same partition of the states: one global attractor per local one
            pairs = set(zip(bf["fate"].values.tolist(), fate.tolist()))
            assert len(pairs) == len({a for a, _ in pairs}) == len({b for _, b in pairs})
            for a, g in pairs:
                if a < 0:
                    assert a == g
                    continue
                assert ds["label"].values[i, j, g] == bf["label"].values[a]
                assert ds["fraction"].values[i, j, g] == float(bf["fraction"].values[a])
                assert ds["fraction_error"].values[i, j, g] == pytest.approx(
                    float(bf["fraction_error"].values[a]), rel=1e-15)
    # the counts and flags agree with the attractor table
    np.testing.assert_array_equal(ds["n_attractors"].values, ds["present"].values.sum(-1))
    assert not ds["chaos"].values.any()
    # a smooth attractor keeps contact (no loss, no back side); the N-2 here loses it
    n1 = ds["label"].values == "N-1"
    assert np.all(ds["contact_loss"].values[n1] == 0)
    assert np.all(ds["contact_loss"].values[ds["label"].values == "N-2"] > 0)


def test_identity_is_one_branch_over_the_map(small):
    ds, _ = small
    # never two points of one identity at the same point, and an identity's label is one of
    # the motions found there
    present = ds["present"].values
    assert present.sum(-1).max() == ds["n_attractors"].values.max()
    # the smooth N-1 of the first row (Fm = 0.5) continues into the second (Fm = 0.56)
    want = ds["desired"].values
    assert want[0, 0] >= 0 and want[0, 0] == want[0, 1]


def _manual_bs(ds, rule):
    P1, P2, A = ds["present"].shape
    out = np.zeros((P1, P2))
    pick = np.full((P1, P2), -1)
    for i in range(P1):
        for j in range(P2):
            cand = [a for a in range(A) if ds["present"].values[i, j, a] and rule(ds, i, j, a)]
            if cand:
                a = min(cand, key=lambda a: ds["amplitude"].values[i, j, a])
                pick[i, j] = a
                out[i, j] = ds["fraction"].values[i, j, a]
    return pick, out


def test_safe_mask_follows_the_thresholds(small):
    ds, _ = small
    smooth = lambda d, i, j, a: (d["macro_period"].values[i, j, a] >= 1  # noqa: E731
                                 and d["contact_loss"].values[i, j, a] == 0
                                 and d["back_contact"].values[i, j, a] == 0)
    pick, bs = _manual_bs(ds, smooth)
    np.testing.assert_array_equal(ds["desired"].values, pick)
    np.testing.assert_array_equal(ds["basin_stability"].values, bs)
    np.testing.assert_allclose(ds["basin_stability_error"].values, np.sqrt(bs * (1 - bs) / 48))
    np.testing.assert_array_equal(ds["safe"].values, (pick >= 0) & (bs >= 0.9))  # the default
    for t in (0.0, 0.3, 0.6, 1.0):
        got = gj.assess_map(ds, thresholds={"basin_stability": t})
        np.testing.assert_array_equal(got["safe"].values, (pick >= 0) & (bs >= t))
    amp = np.where(pick >= 0, np.take_along_axis(ds["amplitude"].values,
                                                 np.maximum(pick, 0)[..., None], -1)[..., 0],
                   np.inf)
    cut = float(np.median(amp[pick >= 0]))
    got = gj.assess_map(ds, thresholds={"basin_stability": 0.0, "amplitude": cut})
    np.testing.assert_array_equal(got["safe"].values, (pick >= 0) & (amp <= cut))
    # the worst attractor: the largest amplitude at the point; thresholds on it
    amps = np.where(ds["present"].values, ds["amplitude"].values, -np.inf)
    np.testing.assert_array_equal(ds["worst"].values, np.argmax(amps, -1))
    np.testing.assert_array_equal(ds["worst_amplitude"].values, amps.max(-1))
    wi = np.where(ds["present"].values, ds["impacts"].values, -np.inf).max(-1)
    got = gj.assess_map(ds, thresholds={"worst_impacts": 0.0})
    np.testing.assert_array_equal(got["safe"].values, (pick >= 0) & (wi <= 0.0))
    # a callable rule: the period-2 motion wanted instead; where there is none, no desired
    got = gj.assess_map(ds, desired=lambda s: s["label"] == "N-2", thresholds={})
    p2, bs2 = _manual_bs(ds, lambda d, i, j, a: d["label"].values[i, j, a] == "N-2")
    np.testing.assert_array_equal(got["desired"].values, p2)
    np.testing.assert_array_equal(got["basin_stability"].values, bs2)
    np.testing.assert_array_equal(got["safe"].values, p2 >= 0)
    assert got.attrs["no_desired"] == int(np.sum(p2 < 0))
    assert json.loads(got.attrs["thresholds"]) == {}


def test_resume_after_an_interruption_is_bit_for_bit(small, monkeypatch):
    ds, d = small
    real = _op._row
    calls = []

    def stop_second(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(_op, "_row", stop_second)
    with pytest.warns(UserWarning, match="interrupted: returning the 1 finished rows of 2"):
        part = gj.operating_map(M, PARAMS, ics=ICS, directory=d / "cut")
    assert part.attrs["complete"] == 0
    np.testing.assert_array_equal(part["computed"].values, [[True, False]] * 4)
    assert not part["safe"].values[:, 1].any()
    assert len(list((d / "cut").glob("chunk_*.npz"))) == 1
    monkeypatch.setattr(_op, "_row", real)
    again = gj.operating_map(M, PARAMS, ics=ICS, directory=d / "cut")
    assert again.attrs["complete"] == 1
    for k in ds.data_vars:
        np.testing.assert_array_equal(again[k].values, ds[k].values, err_msg=k)
    # a finished directory is read back whole: nothing runs
    monkeypatch.setattr(_op, "_row", lambda *a, **k: pytest.fail("a finished row ran again"))
    back = gj.operating_map(M, PARAMS, ics=ICS, directory=d / "run")
    np.testing.assert_array_equal(back["fate"].values, ds["fate"].values)
    # other settings in the same directory are refused
    with pytest.raises(ValueError, match="holds map rows of a run with other settings"):
        gj.operating_map(M, {"Omega": [1.5, 1.6], "Fm": [0.5]}, ics=ICS, directory=d / "run")
    # and the map saves and loads
    path = gj.save(ds, d / "map.npz")
    np.testing.assert_array_equal(gj.load(path)["basin_stability"].values,
                                  ds["basin_stability"].values)


def _toy():
    import jax.numpy as jnp

    return gj.ForcedSystem(lambda t, y, a: jnp.stack([y[1], -a["c"] * y[1] - y[0]]), 1.0,
                           {"c": 0.1, "d": 0.0}, steps_per_period=8)


@pytest.mark.parametrize("kw, exc, msg", [
    (dict(params=[1, 2]), ValueError, "params must be a dict of two parameter names"),
    (dict(params={"Omega": [1.5]}), ValueError, "params must be a dict of two"),
    (dict(params={"Omega": [1.5], 3: [1.0]}), ValueError, "params keys must be parameter names"),
    (dict(params={"Omega": [], "Fm": [1.0]}), ValueError, r"params\['Omega'\]: values is empty"),
    (dict(params={"Omega": [1.5, np.nan], "Fm": [1.0]}), ValueError,
     r"params\['Omega'\]: values must be finite"),
    (dict(params={"Omega": [1.5], "speed": [1.0]}), ValueError, "unknown param 'speed'"),
    (dict(thresholds={"bs": 0.9}), ValueError, "unknown threshold 'bs'; allowed: basin_stability"),
    (dict(thresholds={"basin_stability": 1.5}), ValueError,
     r"thresholds\['basin_stability'\] must be a number in \[0, 1\]"),
    (dict(thresholds={"amplitude": -1.0}), ValueError,
     r"thresholds\['amplitude'\] must be a number >= 0"),
    (dict(desired="violent"), ValueError, "desired must be 'smooth' or a callable"),
    (dict(thresholds=[0.9]), ValueError, "thresholds must be a dict"),
])
def test_bad_input_is_named(kw, exc, msg):
    kw = {"params": {"Omega": [1.5], "Fm": [0.5]}, **kw}
    params = kw.pop("params")
    with pytest.raises(exc, match=msg):
        gj.operating_map(M, params, ics=ICS, **kw)


def test_an_impact_threshold_for_a_system_without_contact_is_refused():
    with pytest.raises(ValueError,
                       match=r"thresholds\['impacts'\] cannot apply: .* has no contact"):
        gj.operating_map(_toy(), {"c": [0.1, 0.2], "d": [0.0]}, ics=np.zeros((4, 2)),
                         thresholds={"impacts": 0.0})


@pytest.mark.slow
def test_coexistence_on_a_line_agrees_with_the_folds_of_continuation():
    # the perfect pair: P-1 and P-2 coexist between the fold of the period-2 branch and the
    # period doubling of P-1 (test_continuation's branch); the map's line at this load
    m = gj.presets.perfect_p2().nondim().replace(Omega=1.2)
    orb = gj.find_periodic_orbit(m, np.array([float(m.Fm) + 1.0, 0.0]), 1)
    br = gj.continue_orbit(m, orb, "Omega", 2.2, ds=0.02, ds_max=0.05)
    ev = json.loads(br.attrs["events"])
    pd = [i for i, e in enumerate(ev) if e["type"] == "period-doubling"]
    b2 = gj.switch_branch(m, br, pd[1], 1.0, ds=0.01, ds_max=0.04, max_points=80)
    fold = min(e["param"] for e in json.loads(b2.attrs["events"]) if e["type"] == "fold")
    doubling = ev[pd[0]]["param"]
    step = 0.05
    vals = np.round(np.arange(1.1, 2.1 + 1e-9, step), 10)
    ds = gj.operating_map(m, {"Omega": vals, "Fm": [float(m.Fm)]}, ics=128)
    lab = ds["label"].values[:, 0]
    both = np.array([{"P-1", "P-2"} <= set(row) for row in lab])
    lo, hi = vals[both].min(), vals[both].max()
    assert lo - step <= fold <= lo + 1e-9
    assert hi <= doubling <= hi + step + 1e-9


def test_cli_map_in_a_subprocess_exits_0_and_resumes(tmp_path):
    import subprocess
    import sys

    (tmp_path / "drawing.json").write_text(
        gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02,
                        thickness_allowance=(20e-6, 20e-6)).to_json())
    cmd = [sys.executable, "-c", "from gearjax._io.cli import run; run()", "map"]
    base = ["--p1", "Omega", "1.5", "1.8", "3", "--p2", "Fm", "0.5", "0.6", "2", "--ics", "16"]
    out = tmp_path / "preset"
    p = subprocess.run(cmd + base + ["--out", str(out)], capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "safe points:" in p.stdout and (out / "map.png").stat().st_size > 10_000
    ds = gj.load(out / "map.npz")
    assert ds["fate"].shape == (3, 2, 16) and ds.attrs["complete"] == 1
    assert len(list((out / "rows").glob("chunk_*.npz"))) == 2
    assert set(ds["label"].values.ravel()) - {""} <= {"N-1", "N-2"}
    # bad input: named, exit 2
    p = subprocess.run(cmd + ["--p1", "Omega", "a", "2", "3", "--out", str(tmp_path / "bad")],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 2 and "--p1 Omega a 2 3: LO and HI must be numbers" in p.stderr
    p = subprocess.run(cmd + ["--geometry", str(tmp_path / "drawing.json"),
                              "--out", str(tmp_path / "bad")],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 2 and "--geometry needs --torque" in p.stderr


def test_attractor_amplitude_is_the_sequential_swing(small):
    # the map's amplitudes come from every mesh of the window sampled at once; the
    # sequential dense swing over the same window gives the same number
    from gearjax._analyses.basins import Catalogue, basin_fractions
    from gearjax._systems.base import as_system

    m = M.replace(Omega=1.7, Fm=0.5)
    s = as_system(m)
    bf = basin_fractions(m, ICS)
    items = Catalogue.from_json(bf.attrs["catalogue"]).items
    amp, contact, impacts = _op._attractor_stats(s, items, 0, 64, 32)
    for a, e in enumerate(items):
        p = int(e["micro_period"])
        W = p * -(-16 // p) if e["periodic"] else 64
        y = np.atleast_2d(np.asarray(e["macro"]))[:1]
        assert amp[a] == pytest.approx(float(np.asarray(s.swing(y, 0, W, 32))[0]), rel=1e-9)
        _, _, c, imp = s.contact_points(y, 0, W, 1)
        np.testing.assert_allclose(contact[a], np.asarray(c)[0], rtol=0, atol=1e-15)
    # a ForcedSystem samples its period (33 instants for spm = 32, both ends included):
    # the toy x'' + 0.1 x' + x = 0 against its closed form at the same instants
    toy = _toy()
    y = np.array([[1.0, 0.0], [0.5, 0.2]])
    hi, lo = toy.step_extremes(y, np.array([0, 3]), 32)
    t = np.arange(33) / 32
    z, w = 0.05, np.sqrt(1 - 0.05 ** 2)
    x = np.exp(-z * t) * (y[:, :1] * np.cos(w * t)
                          + (y[:, 1:] + z * y[:, :1]) / w * np.sin(w * t))
    np.testing.assert_allclose(np.asarray(hi), x.max(1), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(lo), x.min(1), rtol=0, atol=1e-9)
    assert np.asarray(hi)[1] > 0.5 + 0.03  # inside the period, not at its ends


@pytest.mark.slow
def test_cli_map_from_a_drawing(tmp_path):
    from gearjax._io import cli as _cli

    g = gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02,
                        thickness_allowance=(20e-6, 20e-6))
    (tmp_path / "drawing.json").write_text(g.to_json())
    # SI names: the mesh frequency in rad/s, the load in N
    geo = ["map", "--geometry", str(tmp_path / "drawing.json"), "--torque", "20", "--speed", "500",
           "--p1", "omega_m", "8000", "9000", "2", "--p2", "Fm", "800", "1000", "1", "--ics", "8",
           "--out", str(tmp_path / "geo")]
    assert _cli.main(geo) == 0
    ds = gj.load(tmp_path / "geo" / "map.npz")
    assert json.loads(ds.attrs["system"])["type"] == "GearPair" and ds["fate"].shape == (2, 1, 8)


# A linear 4-d system (issue 34; test_tracking's chain, its forcing amplitude f a second
# parameter): two masses, springs k to ground and KC between, damping C·K, mass 1 forced by
# f cos t; one attractor, the periodic steady state, at every (k, f). Along k = 0.6 … 1.4 it
# crosses the first resonance and moves by more than match_distance between every two
# values: identity by the seeds' fates keeps it one branch in each row (by distance alone,
# a birth and a death at every value).
KC, C = 1.5, 0.2
KS = [0.6, 0.8, 1.0, 1.2, 1.4]
FS = [1.0, 1.02]


def _chain_field(t, y, a):
    import jax.numpy as jnp

    K = jnp.array([[a["k"] + KC, -KC], [-KC, a["k"] + KC]])
    return jnp.concatenate([y[2:], -K @ y[:2] - C * K @ y[2:]
                            + jnp.stack([a["f"], 0.0 * a["f"]]) * jnp.cos(t)])


def _chain_response(k, f):
    """The closed form: x(t) = Re[X e^{it}], (K − I + i C K) X = (f, 0); (the complex
    amplitudes X, the state (x1, x2, v1, v2) at t = 0 mod 2π)."""
    K = np.array([[k + KC, -KC], [-KC, k + KC]])
    X = np.linalg.solve(K - np.eye(2) + 1j * C * K, np.array([f, 0.0]))
    return X, np.concatenate([X.real, (1j * X).real])


def test_a_moving_single_attractor_is_one_identity_in_each_row():
    from gearjax._analyses.tracking import _distance

    chain = gj.ForcedSystem(_chain_field, 2 * np.pi, {"k": KS[0], "f": FS[0]},
                            steps_per_period=64)
    for f in FS:  # the premise: every step along k moves it by more than match_distance
        steady = [_chain_response(k, f)[1] for k in KS]
        assert min(_distance(a[None], b[None]) for a, b in zip(steady, steady[1:])) > 0.9
    ics = np.random.default_rng(0).normal(size=(16, 4))
    ds = gj.operating_map(chain, {"k": KS, "f": FS}, ics=ics, max_meshes=600)
    # one identity over the map: one in each row (by distance alone, five), the two rows
    # joined
    assert ds.sizes["attractor"] == 1 and ds["present"].values.all()
    assert (ds["label"].values == "P-1").all()
    np.testing.assert_array_equal(ds["fraction"].values[..., 0], 1.0)
    np.testing.assert_array_equal(ds["fate"].values, 0)
    for i, k in enumerate(KS):
        for j, f in enumerate(FS):
            np.testing.assert_allclose(ds["points"].values[i, j, 0, 0],
                                       _chain_response(k, f)[1], atol=1e-9)
            # the amplitude of x1 sampled 32 times a period (ForcedSystem.step_extremes;
            # the base class's two ends of the period gave 1e-14): within the sampling's
            # bound of the closed form |X1|
            X1 = abs(_chain_response(k, f)[0][0])
            amp = ds["amplitude"].values[i, j, 0]
            assert X1 * np.cos(np.pi / 32) - 1e-9 <= amp <= X1 + 1e-9, (k, f, amp, X1)
