"""The design and identification tools speak to the seam (issue 35): each asks a system for
the capabilities it needs, never for a class, and refuses one without them by a TypeError
naming the capability — before anything heavy runs; `gj.load_step` needs only the core
contract (a named parameter) and is checked on a forced linear oscillator against its
closed form."""

import math

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla

import gearjax as gj
from gearjax._systems.base import as_system


class Decay(gj.AbstractSystem):
    """The core contract only (no observable, clearances, solver, dense output or speed):
    y_{k+1} = a y_k + c, a 4-d state."""

    a: float = 0.5
    c: float = 1.0

    @property
    def dim(self):
        return 4

    @property
    def step_time(self):
        return 1.0

    def step(self, y, k):
        return self.a * y + self.c, jnp.asarray(0)


ZETA, OMEGA, AMP = 0.05, 1.3, 0.4


def _oscillator(F=0.2):
    """x'' + 2ζx' + x = F + A cos(Ω t), one step = one forcing period; F and A are its
    parameters."""
    def field(t, y, a):
        return jnp.stack([y[1], a["F"] + a["A"] * jnp.cos(OMEGA * t) - 2 * ZETA * y[1] - y[0]])

    return gj.ForcedSystem(field, 2 * np.pi / OMEGA, {"F": jnp.asarray(F), "A": jnp.asarray(AMP)},
                           steps_per_period=64, name="oscillator")


def _exact(F, y0, t0, t):
    """The oscillator's exact state at times t from y0 at t0 with constant load F: the
    periodic particular solution plus exp(A (t − t0)) applied to the deviation."""
    A = np.array([[0.0, 1.0], [-1.0, -2 * ZETA]])
    z = AMP / (1 - OMEGA ** 2 + 2j * ZETA * OMEGA)

    def yp(s):
        e = z * np.exp(1j * OMEGA * s)
        return np.array([F + e.real, (1j * OMEGA * e).real])

    return np.stack([yp(s) + sla.expm(A * (s - t0)) @ (np.asarray(y0) - yp(t0)) for s in t])


# ---------------------------------------------------------------------------------------
# refusals by capability
# ---------------------------------------------------------------------------------------
def test_run_up_needs_a_variable_speed():
    for system in (Decay(), _oscillator()):
        with pytest.raises(TypeError, match=r"run_up needs .* gj\.AbstractVariableSpeed .*"
                                            f"a {type(system).__name__} does not declare it"):
            gj.run_up(system, (1.0, 1.1), 1e-3)


def test_load_step_within_a_step_needs_dense_output_or_refinement():
    with pytest.raises(TypeError, match=r"load_step with spm = 16 .* gj\.AbstractDenseOutput "
                                        r".* gj\.AbstractRefinable .* a Decay declares neither"):
        gj.load_step(Decay(), 2.0, param="c")
    with pytest.raises(ValueError, match=r"unknown param 'Fm' for Decay"):
        gj.load_step(Decay(), 2.0)  # the default parameter is the gear's mean load


def test_load_step_of_the_core_contract_is_its_map():
    # y_{k+1} = a y_k + c: from y0 the closed form y_k = c_k/(1 − a) + a^k (y0 − c/(1 − a))
    a, c0, c1, at, n = 0.5, 1.0, 3.0, 4, 10
    ds = gj.load_step(Decay(a=a, c=c0), c1, param="c", at_mesh=at, n_meshes=n, spm=1,
                      y0=np.zeros(4))
    y, ref = np.zeros(4), []
    for k in range(n):
        ref.append(y.copy())
        y = a * y + (c0 if k < at else c1)
    np.testing.assert_allclose(ds["state"].values[:, 0], np.array(ref), rtol=0, atol=1e-14)
    np.testing.assert_array_equal(ds["c"].values, [c0] * at + [c1] * (n - at))
    assert "x" not in ds and ds.attrs["c_after"] == c1  # no observable declared


@pytest.mark.parametrize("tool", ["shock_robustness", "recovery_time"])
def test_torque_shocks_of_a_4d_system_need_the_meshing(tool):
    # refused before the attractor is even read (a dummy one here would be a ValueError)
    args = ({},) if tool == "shock_robustness" else ({}, [0.1])
    with pytest.raises(TypeError, match=r"directions='torque' \(a 4-d state.* needs a system "
                                        r"with the capability gj\.AbstractMeshing"):
        getattr(gj, tool)(Decay(), *args)
    with pytest.raises(ValueError, match="attractor must be a result of gj.basins"):
        getattr(gj, tool)(Decay(), *args, directions=np.eye(4)[:1])  # explicit: any system


def test_operating_map_thresholds_need_their_capabilities():
    ics = np.zeros((4, 4))
    with pytest.raises(ValueError, match=r"thresholds\['amplitude'\] cannot apply: .* declares "
                                         r"no observable .* gj\.AbstractObservable"):
        gj.operating_map(Decay(), {"a": [0.5], "c": [1.0]}, ics=ics,
                         thresholds={"amplitude": 1.0})
    with pytest.raises(ValueError, match=r"thresholds\['worst_impacts'\] cannot apply: .* no "
                                         r"contact states .* gj\.AbstractClearances"):
        gj.operating_map(_oscillator(), {"F": [0.2], "A": [AMP]}, ics=ics[:, :2],
                         thresholds={"worst_impacts": 1.0})


def _record():
    t = np.arange(64 * 16) * (2 * np.pi / 300.0) / 16
    return gj.TERecord(t, 1e-6 * np.cos(300.0 * t), omega_m=300.0, first_mesh=0)


def test_diagnosis_tools_need_the_meshing():
    with pytest.raises(TypeError, match=r"signature's pair needs .* gj\.AbstractMeshing .* a "
                                        "ForcedSystem does not declare it"):
        gj.signature(_record(), pair=_oscillator())
    with pytest.raises(TypeError, match=r"synthetic_encoders needs .* "
                                        r"gj\.AbstractVariableSpeed .* a Decay does not"):
        gj.synthetic_encoders(Decay(), 10)


def test_a_solver_needs_a_system_that_has_one():
    with pytest.raises(TypeError, match=r"solver=.* a ForcedSystem does not declare the "
                                        r"capability gj\.AbstractSolved"):
        gj.classify(_oscillator(), np.zeros((1, 2)), solver=gj.Solver())
    gs = as_system(gj.presets.perfect_p2().nondim())
    assert as_system(gs, gj.Solver(substeps=8)).solver.substeps == 8  # AbstractSolved: used
    with pytest.raises(TypeError, match=r"system must be a gj\.AbstractSystem .* registered "
                                        r"family \(a gj\.Model, a gj\.GearPair, a "
                                        r"gj\.RotorBearing, a gj\.RotorBearingPair\), got float"):
        as_system(3.0)


# ---------------------------------------------------------------------------------------
# load_step on a forced system: the closed form
# ---------------------------------------------------------------------------------------
def test_load_step_of_a_forced_oscillator_is_its_closed_form():
    F0, F1, at, n, spm = 0.2, 1.0, 3, 8, 4
    y0 = np.array([0.3, -0.1])
    ds = gj.load_step(_oscillator(F0), F1, param="F", at_mesh=at, n_meshes=n, spm=spm, y0=y0)
    T = 2 * np.pi / OMEGA
    t = (np.arange(n)[:, None] + np.arange(spm)[None] / spm).ravel() * T
    before, after = t < at * T, t >= at * T
    ref = np.empty((len(t), 2))
    ref[before] = _exact(F0, y0, 0.0, t[before])
    y_step = _exact(F0, y0, 0.0, [at * T])[0]
    ref[after] = _exact(F1, y_step, at * T, t[after])
    got = ds["state"].values.reshape(-1, 2)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)  # measured: ~1e-13
    np.testing.assert_array_equal(ds["x"].values.ravel(), got[:, 0])  # the observable y[0]
    np.testing.assert_array_equal(ds["F"].values, [F0] * at + [F1] * (n - at))
    amp = 0.5 * (ref[:, 0].reshape(n, spm).max(1) - ref[:, 0].reshape(n, spm).min(1))
    np.testing.assert_allclose(ds["amplitude"].values, amp, atol=1e-9)
    assert math.isclose(ds.attrs["F_after"], F1) and ds.attrs["param"] == "F"


def test_load_step_keeps_the_deprecated_keyword():
    m = gj.presets.neighboring_p2().nondim().replace(Omega=1.6)
    with pytest.warns(DeprecationWarning, match="Fm_after= is deprecated"):
        old = gj.load_step(m, Fm_after=2.0 * float(m.Fm), at_mesh=2, n_meshes=4, n_transient=5)
    new = gj.load_step(m, 2.0 * float(m.Fm), at_mesh=2, n_meshes=4, n_transient=5)
    np.testing.assert_array_equal(old["x"].values, new["x"].values)
    assert new.attrs["Fm_after"] == 2.0 * float(m.Fm)
