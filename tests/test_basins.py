"""Basins of attraction: exact basins of constructed systems, brute force against cell
mapping, the gear pair against gj.classify, Duffing against scipy, resume, metrics on
synthetic label images, bad input."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import gearjax as gj
from gearjax._analyses import basins as _basins


# A constructed system with exactly known basins: in X = x − c v², X' = s (X − X³), v' = −v.
# s = +1: attractors (±1, 0), the basins split along the parabola x = c v².
# s = −1: one attractor (0, 0) for |X| < 1; |X| > 1 blows up in finite time (diverged).
def _toy(t, y, a):
    c, s = a
    X = y[0] - c * y[1] ** 2
    dv = -y[1]
    return jnp.stack([s * (X - X ** 3) + 2 * c * y[1] * dv, dv])


def _toy_system(c, s):
    return gj.ForcedSystem(_toy, 1.0, (jnp.asarray(c), jnp.asarray(s)), steps_per_period=8,
                           name="toy")


KW = dict(batch=256, discover_meshes=12, max_meshes=400)
GRID = dict(x=(-1.5, 1.5, 24), v=(-1.2, 1.2, 20))


@pytest.fixture(scope="module")
def toy_brute():
    return _basins.basins(_toy_system(0.4, 1.0), **GRID, **KW)


def _exact_side(ds, c):
    X, V = np.meshgrid(ds.x.values, ds.v.values)
    return X - c * V ** 2


def test_known_basins_brute_and_cell(toy_brute):
    ds = toy_brute
    assert sorted(ds["label"].values.tolist()) == ["P-1", "P-1"]
    px = ds["points_x"].values[:, 0]
    np.testing.assert_allclose(np.sort(px), [-1.0, 1.0], atol=1e-6)  # the attractors (±1, 0)
    np.testing.assert_allclose(ds["points_v"].values[:, 0], 0.0, atol=1e-6)
    plus = int(np.argmax(px))
    side = _exact_side(ds, 0.4)
    dx = float(ds.x[1] - ds.x[0])
    away = np.abs(side) > 2 * dx
    exact = np.where(side > 0, plus, 1 - plus)
    assert np.all(ds["basin"].values[away] == exact[away])
    assert np.isclose(ds["fraction"].sum(), 1.0)
    # cell mapping agrees with brute force off its boundary cells
    dc = _basins.basins(_toy_system(0.4, 1.0), method="cell", **GRID, **KW)
    assert 0 <= dc.attrs["boundary_fraction"] < 0.5
    lab_c = dc["label"].values[dc["basin"].values]
    lab_b = ds["label"].values[ds["basin"].values]
    pc = dc["points_x"].values[dc["basin"].values, 0]
    pb = ds["points_x"].values[ds["basin"].values, 0]
    assert np.all(lab_c[away] == lab_b[away]) and np.allclose(pc[away], pb[away], atol=1e-6)
    # metrics of a smooth boundary: not fractal
    assert dc.attrs["fractal_boundary"] == 0 and ds.attrs["boundary_basin_entropy"] <= math.log(2)


def test_one_attractor_and_diverging_points():
    # s = −1: (0, 0) attracts |X| < 1; outside it the solution blows up (diverged, −1)
    fs = _toy_system(0.0, -1.0)
    ds = _basins.basins(fs, x=(-0.8, 0.8, 12), v=(-1.0, 1.0, 10), **KW)
    assert ds.sizes["attractor"] == 1 and ds["label"].item() == "P-1"
    assert np.all(ds["basin"].values == 0) and float(ds["fraction"][0]) == 1.0
    assert float(ds["fraction_error"][0]) == 0.0
    ds2 = _basins.basins(fs, x=(-2.0, 2.0, 12), v=(-1.0, 1.0, 10), **KW)
    X = ds2.x.values[None, :] * np.ones((10, 1))
    b = ds2["basin"].values
    assert np.all(b[np.abs(X) > 1.1] == -1) and np.all(b[np.abs(X) < 0.9] == 0)
    assert np.isclose(ds2.attrs["diverged_fraction"], np.mean(b == -1))
    np.testing.assert_allclose(ds2["points_x"].values[0, 0], 0.0, atol=1e-8)


def test_basin_fractions_monte_carlo_exact():
    rng = np.random.default_rng(3)
    ics = np.stack([rng.uniform(-1.5, 1.5, 300), rng.uniform(-1.0, 1.0, 300)], 1)
    out = gj.basin_fractions(_toy_system(0.4, 1.0), ics, **KW)
    side = ics[:, 0] - 0.4 * ics[:, 1] ** 2
    plus = int(np.argmax(out["points_x"].values[:, 0]))
    clear = np.abs(side) > 0.05
    exact = np.where(side > 0, plus, 1 - plus)
    assert np.all(out["fate"].values[clear] == exact[clear])
    f = out["fraction"].values[plus]
    assert abs(f - np.mean(side > 0)) <= np.mean(~clear) + 1e-12
    np.testing.assert_allclose(out["fraction_error"].values[plus], np.sqrt(f * (1 - f) / 300))


def test_resume_equals_uninterrupted(tmp_path, monkeypatch, toy_brute):
    fs = _toy_system(0.4, 1.0)
    full = _basins.basins(fs, **GRID, **KW, directory=tmp_path / "a", chunk=150)
    # an uninterrupted chunked run equals the unchunked one where it counts: the labels of
    # the attractors at every point (indices may be numbered in another order)
    assert np.array_equal(full["label"].values[full["basin"].values],
                          toy_brute["label"].values[toy_brute["basin"].values])
    calls = {"n": 0}
    orig = _basins.Runner.run

    def dies(self, ics, progress=None, gidx=None):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return orig(self, ics, progress, gidx)

    monkeypatch.setattr(_basins.Runner, "run", dies)
    with pytest.warns(UserWarning, match="interrupted"):
        part = _basins.basins(fs, **GRID, **KW, directory=tmp_path / "b", chunk=150)
    assert part.attrs["complete"] == 0 and np.sum(part["basin"].values == -2) > 0
    monkeypatch.setattr(_basins.Runner, "run", orig)
    again = _basins.basins(fs, **GRID, **KW, directory=tmp_path / "b", chunk=150)
    assert again.attrs["complete"] == 1
    for name in ("basin", "steps", "points_x", "points_v", "fraction"):
        assert np.array_equal(again[name].values, full[name].values, equal_nan=True), name
    assert again.attrs["catalogue"] == full.attrs["catalogue"]
    # the same directory with other settings is refused
    with pytest.raises(ValueError, match="different settings"):
        _basins.basins(fs, x=(-1.5, 1.5, 25), v=(-1.2, 1.2, 20), **KW, directory=tmp_path / "b",
                       chunk=150)
    # saved and read back
    path = gj.save(again, tmp_path / "basins.npz")
    back = gj.load(path)
    assert np.array_equal(back["basin"].values, again["basin"].values)


def _duffing(t, y, a):
    return jnp.stack([y[1], -0.15 * y[1] + y[0] - y[0] ** 3 + 0.2 * jnp.cos(t)])


def test_duffing_against_scipy():
    # damping 0.25: the benchmark's 0.15 gives nearly riddled basins (α ≈ 0.08, see
    # docs/basins.md), where a point's fate depends on rounding and no independent
    # integrator can confirm it pointwise; with 0.25 the basins are smooth enough to check
    def duff(t, y, a):
        return jnp.stack([y[1], -a * y[1] + y[0] - y[0] ** 3 + 0.2 * jnp.cos(t)])

    fs = gj.ForcedSystem(duff, 2 * np.pi, jnp.asarray(0.25), steps_per_period=64, name="duffing")
    ds = _basins.basins(fs, x=(-2.2, 2.2, 24), v=(-2.2, 2.2, 24), batch=256)
    b = ds["basin"].values
    assert np.all(b >= 0)
    pts = np.stack([ds["points_x"].values[:, 0], ds["points_v"].values[:, 0]], 1)
    # points whose four neighbours agree (off the boundary), a random sample of them
    inner = np.zeros_like(b, bool)
    c = b[1:-1, 1:-1]
    inner[1:-1, 1:-1] = ((b[:-2, 1:-1] == c) & (b[2:, 1:-1] == c) & (b[1:-1, :-2] == c)
                         & (b[1:-1, 2:] == c))
    cand = np.argwhere(inner)
    assert len(cand) >= 20
    pick = cand[np.random.default_rng(0).choice(len(cand), 8, replace=False)]
    h = float(ds.x[1] - ds.x[0])

    def f(t, y):
        return [y[1], -0.25 * y[1] + y[0] - y[0] ** 3 + 0.2 * np.cos(t)]

    def fate(y0):
        T = 2 * np.pi * 60
        sol = solve_ivp(f, (0, T), y0, method="DOP853", rtol=1e-10, atol=1e-12, t_eval=[T])
        d = np.linalg.norm(pts - sol.y[:, -1], axis=1)
        return int(np.argmin(d)) if d.min() < 1e-4 else -9

    robust = 0
    for j, i in pick:
        y0 = np.array([ds.x.values[i], ds.v.values[j]])
        ref = [fate(y0 + dy) for dy in ([0, 0], [h / 4, 0], [-h / 4, 0], [0, h / 4], [0, -h / 4])]
        # this basin is nearly riddled (α ≈ 0.08): keep the points whose fate scipy finds the
        # same under perturbations of a quarter grid spacing (inside their basin at the grid's
        # resolution), and there the labels must agree
        if len(set(ref)) == 1 and ref[0] >= 0:
            robust += 1
            assert ref[0] == b[j, i]
    assert robust >= 4


def test_fixed_step_accuracy_against_adaptive():
    fixed = gj.ForcedSystem(_duffing, 2 * np.pi, None, steps_per_period=64)
    adapt = gj.ForcedSystem(_duffing, 2 * np.pi, None)
    ys = np.random.default_rng(1).uniform(-2, 2, (8, 2))
    a = np.asarray(gj._systems.base.as_system(fixed).block(jnp.asarray(ys), 0, 1)[0])
    b = np.asarray(gj._systems.base.as_system(adapt).block(jnp.asarray(ys), 0, 1)[0])
    assert np.max(np.abs(a - b)) < 1e-6  # docs/basins.md states the measured figure


@pytest.fixture(scope="module")
def gear_bistable():
    m = gj.presets.bistable().nondim()
    grid = dict(x=(-1.0, 3.5, 16), v=(-1.5, 1.5, 14))
    return m, grid, _basins.basins(m, **grid, batch=256), _basins.basins(m, **grid, method="cell",
                                                                         batch=256)


def test_gear_bistable_brute_cell_and_classify(gear_bistable):
    m, grid, ds, dc = gear_bistable
    labels = set(ds["label"].values.tolist())
    assert {"P-1", "P-2"} <= labels
    big = ds["label"].values[np.argsort(-ds["fraction"].values)[:2]]
    assert set(big) == {"P-1", "P-2"}
    lab_b = ds["label"].values[ds["basin"].values]
    lab_c = dc["label"].values[dc["basin"].values]
    assert np.mean(lab_b == lab_c) >= 0.9
    # grid points against gj.classify run independently from the same states (300 transient
    # meshes, no early stopping)
    rng = np.random.default_rng(0)
    ij = np.stack([rng.integers(0, 14, 24), rng.integers(0, 16, 24)], 1)
    ys = np.stack([ds.x.values[ij[:, 1]], ds.v.values[ij[:, 0]]], 1)
    mo = gj.classify(m, jnp.asarray(ys), n_transient=600, lyapunov=False)
    ref = np.asarray(mo.label)
    ok = np.isin(ref, ["P-1", "P-2"])
    got = lab_b[ij[:, 0], ij[:, 1]]
    assert ok.sum() >= 20 and np.mean(got[ok] == ref[ok]) >= 0.9
    # the attractors' section points are those classify finds
    for a, lab in enumerate(ds["label"].values):
        sel = ref == lab
        if lab in ("P-1", "P-2") and sel.any():
            mp = mo[int(np.nonzero(sel)[0][0])].points[-2:]
            pts = np.stack([ds["points_x"].values[a], ds["points_v"].values[a]], 1)
            pts = pts[np.isfinite(pts[:, 0])]
            d = np.min(np.linalg.norm(pts[:, None] - mp[None], axis=-1), axis=0)
            assert np.all(d < 1e-4)


def test_basin_entropy_synthetic():
    cb = (np.indices((8, 8)).sum(0) % 2)  # checkerboard: every 2 × 2 box half and half
    e = gj.basin_entropy(cb, box=2)
    assert np.isclose(e["S_b"], math.log(2)) and np.isclose(e["S_bb"], math.log(2))
    assert not e["fractal"]
    half = np.zeros((8, 8), int)
    half[:, 4:] = 1  # split along box edges: no box holds two outcomes
    e = gj.basin_entropy(half, box=2)
    assert e["S_b"] == 0.0 and e["boundary_boxes"] == 0
    mid = np.zeros((8, 8), int)
    mid[:, 3:] = 1  # split through the middle of one column of boxes: 4 of 16 boxes at ln 2
    e = gj.basin_entropy(mid, box=2)
    assert np.isclose(e["S_b"], math.log(2) / 4) and np.isclose(e["S_bb"], math.log(2))
    three = np.tile(np.array([[0, 1, 2], [1, 2, 0], [2, 0, 1]]), (4, 4))  # ln 3 in every box
    e = gj.basin_entropy(three, box=3)
    assert np.isclose(e["S_b"], math.log(3)) and e["fractal"]
    with pytest.raises(ValueError, match="box"):
        gj.basin_entropy(cb, box=0)


def test_uncertainty_exponent_synthetic():
    n = 512
    line = np.zeros((n, n), int)
    line[:, n // 2:] = 1
    u = gj.uncertainty_exponent(line)
    assert abs(u["alpha"] - 1.0) < 1e-9  # f(ε) = 2ε / width exactly
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 2, (64, 64))  # a riddled image: every point uncertain, α = 0
    assert abs(gj.uncertainty_exponent(noise)["alpha"]) < 0.05


@pytest.mark.parametrize("kw, match", [
    (dict(x=(1.0, 1.0, 10)), "lo must be < hi"),
    (dict(x=(0.0, 1.0, 1)), "n must be an integer >= 2"),
    (dict(v=(0.0, float("nan"), 10)), "finite"),
    (dict(v=(0.0, float("inf"), 10)), "finite"),
    (dict(x=(0.0, 1.0)), r"\(lo, hi, n\)"),
    (dict(method="grid"), "method must be one of"),
    (dict(section="meso"), "section must be one of"),
    (dict(stop_after=(0, 2)), "stop_after"),
    (dict(match_tol=-1.0), "match_tol"),
    (dict(batch=0), "batch"),
    (dict(margin=9), "margin"),
    (dict(start=-1), "start"),
])
def test_bad_input(kw, match):
    args = dict(x=(-1.0, 1.0, 4), v=(-1.0, 1.0, 4))
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        _basins.basins(_toy_system(0.4, 1.0), **args)


def test_bad_input_fate_grid_too_large():
    seed = gj.presets.seed().nondim()  # r = 546: one fate grid per mesh phase on Σ_μ
    with pytest.raises(ValueError, match="section='macro'"):
        gj.basins(seed, x=(-1.0, 1.0, 300), v=(-1.0, 1.0, 300), section="micro")


def test_bad_input_fractions_and_system():
    fs = _toy_system(0.4, 1.0)
    with pytest.raises(ValueError, match=r"ics must be an array of initial states \(B, 2\)"):
        gj.basin_fractions(fs, np.zeros((4, 3)))
    with pytest.raises(ValueError, match="finite"):
        gj.basin_fractions(fs, np.array([[0.0, np.nan]]))
    with pytest.raises(TypeError, match="system must be"):
        gj.basins("a gear", x=(-1.0, 1.0, 4), v=(-1.0, 1.0, 4))


def test_micro_section_with_r3_matches_macro():
    # r = 3: on Σ_μ the fate grid holds one copy per mesh phase and lookups run every mesh;
    # the basins of the start states must be those found on Σ_M
    m = gj.presets.grouped_r3().replace(omega_m=1.7e4).nondim()
    assert m.r == 3
    grid = dict(x=(-1.0, 3.5, 10), v=(-1.5, 1.5, 8))
    mac = _basins.basins(m, **grid, batch=256)
    mic = _basins.basins(m, **grid, batch=256, section="micro")
    lab_a = mac["label"].values[mac["basin"].values]
    lab_i = mic["label"].values[mic["basin"].values]
    assert {"N-1", "N-2"} <= set(mac["label"].values.tolist())
    assert np.mean(lab_a == lab_i) >= 0.95
    # N-2 on Σ_M: two points, matched as a whole; on Σ_μ its 2 clusters of 3 points
    a = int(np.nonzero(mac["label"].values == "N-2")[0][0])
    assert np.isfinite(mac["points_x"].values[a]).sum() == 2
    assert int(mac["n_clusters"][a]) == 2 and int(mac["micro_period"][a]) == 6
