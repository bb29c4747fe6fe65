"""The clearance engine (gearjax/_core/clearance.py) against references that do not come
from it: the single mesh engine (an independent implementation of the same exact method for
one coordinate), Liouville's formula for the tangent map, and finite differences of an
independent scipy integrator (tests/rb_reference.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from rb_reference import rb_flow

import gearjax as gj
from gearjax._core import clearance as cl


@pytest.fixture(scope="module")
def model():
    return gj.presets.get("neighboring_p2").nondim()


@pytest.fixture(scope="module")
def rb(model):
    return gj.RotorBearing(model, mu_p=0.6, mu_g=0.9, gamma_p=2.0, gamma_g=3.0, beta_p=0.4,
                           beta_g=0.7)


def test_single_mesh_as_a_form_equals_the_single_mesh_engine(model):
    """One coordinate, one clearance: the general engine and the specialised 2-d engine
    (another implementation) agree on states, contact time fractions and impacts."""
    form = cl.single_form(model)
    n_sub = cl.form_substeps(form)
    assert n_sub == gj.auto_substeps(model)
    solver = gj.Solver(substeps=n_sub)
    rng = np.random.default_rng(0)
    Y = np.c_[rng.uniform(-3, 3, 32), rng.uniform(-1.5, 1.5, 32)]
    tab = cl.form_tables(form, n_sub)
    z, st, fr, imp = cl.form_iterate(form, tab, jnp.asarray(Y), 0, 20, solver, True)
    ref = gj.iterate(model, Y, 20, last_only=True, solver=solver)
    assert np.all(np.asarray(st) == 0) and np.all(np.asarray(ref.status) == 0)
    err = np.max(np.abs(np.asarray(z) - np.asarray(ref.y)))
    assert err < 1e-9, err
    assert np.max(np.abs(np.asarray(fr[:, 0]) - np.asarray(ref.contact))) < 1e-9
    assert np.array_equal(np.asarray(imp[:, 0]), np.asarray(ref.impacts))
    assert int(np.sum(ref.impacts)) > 0  # the states do impact


def test_tangent_map_obeys_liouville(rb):
    """det of the one-mesh Jacobian (through every located switch) equals exp(trace · T):
    the trace of the linear part is constant and the field is continuous at switches."""
    y0 = np.asarray(rb.static_state()) + np.array([1.5, 0.3, -0.4, 0.8, 0.2, -0.3])
    J = jax.jacfwd(lambda y: gj.mesh_map(rb, y, 2))(jnp.asarray(y0))
    want = float(np.exp(float(rb.trace()) * float(rb.mesh.T)))
    got = float(np.linalg.det(np.asarray(J)))
    assert abs(got - want) < 1e-9 * max(1.0, want), (got, want)


def test_tangent_map_against_finite_differences_of_scipy(rb):
    """The engine's jvp through the switches of a mesh against central differences of the
    independent scipy integrator."""
    y0 = np.asarray(rb.static_state()) + np.array([1.5, 0.3, -0.4, 0.8, 0.2, -0.3])
    log: list = []
    rb_flow(rb, y0, 2, 1, log=log)
    assert len(log) >= 2  # switches of the mesh and of the bearings happen in this mesh
    J = np.asarray(jax.jacfwd(lambda y: gj.mesh_map(rb, y, 2))(jnp.asarray(y0)))
    h = 1e-5
    for i in (0, 1, 4):
        e = np.zeros(6)
        e[i] = h
        fd = (np.asarray(rb_flow(rb, y0 + e, 2, 1)) - np.asarray(rb_flow(rb, y0 - e, 2, 1)))
        fd = fd.reshape(-1)[-6:] / (2 * h)
        assert np.max(np.abs(J[:, i] - fd)) < 1e-5 * max(1.0, np.max(np.abs(fd))), i
