"""The device-resident runner (issue 24): labels against the per-mesh host runner it
replaced (saved from it on a resolved grid) and against gj.classify, a queue split into
parts, and the automatic fixed step of a ForcedSystem against the adaptive solver."""

import pathlib

import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj
from gearjax._analyses.basins import runner as _runner
from gearjax._systems.base import as_system
from gearjax._systems.forced import auto_fixed_step

DATA = pathlib.Path(__file__).parent / "data"


def _labels(basin, label):
    return np.where(basin >= 0, np.asarray(label)[np.clip(basin, 0, None)], basin.astype(str))


@pytest.fixture(scope="module")
def bistable():
    z = np.load(DATA / "old_runner_bistable.npz")
    x, v = z["x"], z["v"]
    m = gj.presets.bistable().nondim()
    ds = gj.basins(m, x=(float(x[0]), float(x[-1]), len(x)), v=(float(v[0]), float(v[-1]), len(v)),
                   batch=256)
    return m, z, ds


def test_labels_equal_the_per_mesh_runners(bistable):
    m, z, ds = bistable
    new = _labels(ds["basin"].values, ds["label"].values)
    old = _labels(z["basin"], z["label"])
    assert new.shape == old.shape
    # the one rule change (candidates of a cell tried together) leaves every label here
    assert np.mean(new == old) >= 0.995
    # each attractor's section points are the old runner's, to the classification's accuracy
    for a, lab in enumerate(ds["label"].values):
        pts = np.stack([ds["points_x"].values[a], ds["points_v"].values[a]], 1)
        pts = pts[np.isfinite(pts[:, 0])]
        olds = [z["points"][b] for b, lb in enumerate(z["label"]) if lb == lab]
        olds = [p[np.isfinite(p[:, 0])] for p in olds]
        d = min(np.max(np.min(np.linalg.norm(pts[:, None] - p[None], axis=-1), axis=1))
                for p in olds)
        assert d < 1e-6
    assert ds.attrs["queue_chunk"] == _runner.QUEUE_CHUNK


def test_labels_against_classify_on_a_sample(bistable):
    m, z, ds = bistable
    rng = np.random.default_rng(4)
    j = rng.integers(0, ds.sizes["v"], 32)
    i = rng.integers(0, ds.sizes["x"], 32)
    ys = np.stack([ds.x.values[i], ds.v.values[j]], 1)
    mo = gj.classify(m, jnp.asarray(ys), n_transient=600, lyapunov=False)
    ref = np.asarray(mo.label)
    got = _labels(ds["basin"].values, ds["label"].values)[j, i]
    ok = np.isin(ref, ["P-1", "P-2"])
    assert ok.sum() >= 28 and np.all(got[ok] == ref[ok])


def _toy(t, y, a):
    X = y[0] - 0.4 * y[1] ** 2
    dv = -y[1]
    return jnp.stack([X - X ** 3 + 0.8 * y[1] * dv, dv])


def test_a_queue_split_into_parts_gives_the_same_fates(monkeypatch):
    fs = gj.ForcedSystem(_toy, 1.0, None, steps_per_period=8, name="toy")
    ics = np.random.default_rng(2).uniform(-1.4, 1.4, (300, 2))
    whole = gj.basin_fractions(fs, ics, batch=256, discover_meshes=12, max_meshes=400)
    default = _runner.QUEUE_CHUNK
    monkeypatch.setattr(_runner, "QUEUE_CHUNK", 64)
    parts = gj.basin_fractions(fs, ics, batch=256, discover_meshes=12, max_meshes=400)
    assert parts.attrs["queue_chunk"] == 64 and whole.attrs["queue_chunk"] == default
    # one device call per candidate step at most, each many steps of the working set
    assert 1 <= whole.attrs["device_calls"] < whole.attrs["device_steps"]
    lab = lambda d: _labels(d["fate"].values, d["label"].values)  # noqa: E731
    assert np.array_equal(lab(whole), lab(parts))
    # the exact basins: X = x − 0.4 v² > 0 goes to (1, 0), < 0 to (−1, 0)
    side = ics[:, 0] - 0.4 * ics[:, 1] ** 2
    px = whole["points_x"].values[whole["fate"].values, 0]
    away = np.abs(side) > 0.05
    assert np.all(np.sign(px[away]) == np.sign(side[away]))


def _duffing(t, y, a):
    return jnp.stack([y[1], -0.15 * y[1] + y[0] - y[0] ** 3 + 0.2 * jnp.cos(t)])


def test_automatic_fixed_step_meets_its_target_against_the_adaptive_solver():
    fs = gj.ForcedSystem(_duffing, 2 * np.pi, None, name="duffing")
    ys = np.random.default_rng(3).uniform(-2.2, 2.2, (200, 2))
    fixed, note = auto_fixed_step(fs, ys, 1e-9)
    N = fixed.steps_per_period
    assert N in (16, 32, 64, 128, 256) and note.startswith(f"fixed, {N} Dopri8 steps")
    # the independent reference: the adaptive solver at a tighter tolerance than its default
    tight = gj.ForcedSystem(_duffing, 2 * np.pi, None, rtol=1e-12, atol=1e-14)
    probe = jnp.asarray(ys[:16])
    a = np.asarray(as_system(fixed).block(probe, 0, 1)[0])
    b = np.asarray(as_system(tight).block(probe, 0, 1)[0])
    assert np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))) < 1e-8
    # a target no step count meets keeps the adaptive solver, and says so
    same, why = auto_fixed_step(fs, ys, 1e-17)
    assert same is fs and why.startswith("adaptive") and "no fixed step count" in why
    # switches: never a fixed step
    sw = gj.ForcedSystem(_duffing, 2 * np.pi, None, switches=(lambda t, y, a: y[0],))
    same, why = auto_fixed_step(sw, ys, 1e-9)
    assert same is sw and "switching surface" in why
    with pytest.raises(ValueError, match="step_tol must be None"):
        gj.basin_fractions(fs, ys, step_tol=-1.0)


def test_basins_of_a_natural_forced_system_are_those_of_the_fixed_step():
    # damping 0.25: a smooth boundary (0.15, the benchmark's, is nearly riddled: there the
    # fractions are compared on the 200 x 200 grid, benchmarks/basins.py)
    def duff(t, y, a):
        return jnp.stack([y[1], -0.25 * y[1] + y[0] - y[0] ** 3 + 0.2 * jnp.cos(t)])

    natural = gj.ForcedSystem(duff, 2 * np.pi, None, name="duffing")
    fixed = gj.ForcedSystem(duff, 2 * np.pi, None, steps_per_period=64, name="duffing")
    grid = dict(x=(-2.2, 2.2, 20), v=(-2.2, 2.2, 20), batch=256)
    a = gj.basins(natural, **grid)
    b = gj.basins(fixed, **grid)
    assert a.attrs["integrator"].startswith("fixed")
    la = a["points_x"].values[a["basin"].values, 0]
    lb = b["points_x"].values[b["basin"].values, 0]
    assert np.mean(np.abs(la - lb) < 1e-6) >= 0.99
