"""The rotor–bearing presets show what their docstrings say (contact statistics of the exact
engine; the single mesh limit against the independent single mesh engine)."""

import numpy as np
import pytest

import gearjax as gj


def _settled(pair, n_states=6, transient=200, n=50):
    rb = pair.nondim()
    rng = np.random.default_rng(0)
    y0 = np.asarray(rb.static_state()) + rng.uniform(-1, 1, (n_states, 6)) * np.array(
        [3.0, 0.5, 0.5, 2.0, 1.0, 1.0])
    y = gj.iterate(rb, y0, transient, last_only=True)
    it = gj.iterate(rb, y.y, n, start=transient, last_only=True)
    assert np.all(np.asarray(it.status) == 0)
    return it, n


def test_bearing_clearance_rattles_its_bearings():
    it, n = _settled(gj.presets.rotor_bearing("bearing_clearance"))
    imp = np.asarray(it.impacts) / n  # per mesh: mesh, bearing_p, bearing_g
    assert imp.shape == (6, 3)
    assert np.all(imp[:, 1:] >= 0.5)  # every state: the bearings impact every other mesh
    free = np.asarray(it.contact)[:, 1:, 1]
    assert np.all(free > 0.3)


def test_preloaded_bearings_stay_closed():
    it, _ = _settled(gj.presets.rotor_bearing("preloaded_bearings"))
    assert np.all(np.asarray(it.impacts)[:, 1:] == 0)
    fr = np.asarray(it.contact)
    assert np.allclose(fr[:, 1, 2], 1.0) and np.allclose(fr[:, 2, 0], 1.0)


@pytest.mark.slow
def test_rigid_bearings_are_the_single_mesh():
    """One mesh from the same states: the pair's mesh compression s̄ = x̄ + ȳ_p − ȳ_g against
    the single mesh engine's x̄ (MODEL.md §2), within O(F̄/γ)."""
    pair = gj.presets.rotor_bearing("rigid_bearings")
    rb = pair.nondim()
    m = rb.mesh
    rng = np.random.default_rng(1)
    x = float(m.Fm) + 1 + rng.uniform(-2, 2, 6)
    v = rng.uniform(-1, 1, 6)
    yp = -float(m.Fm) / float(rb.gamma_p)
    yg = float(m.Fm) / float(rb.gamma_g)
    Y6 = np.stack([x - yp + yg, np.full(6, yp), np.full(6, yg), v, 0 * v, 0 * v], 1)
    a = gj.iterate(rb, Y6, 1, last_only=True).y
    b = gj.iterate(m, np.stack([x, v], 1), 1, last_only=True).y
    s = np.asarray(a[:, 0] + a[:, 1] - a[:, 2])
    assert np.max(np.abs(s - np.asarray(b[:, 0]))) < 20 * max(1.0, float(m.Fm)) / float(rb.gamma_p)
