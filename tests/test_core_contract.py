"""The small core contract and the capabilities a system declares by inheriting them."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj
import gearjax.internal as gi
from gearjax._systems.base import AbstractSystem, Setter


class Rotation(AbstractSystem):
    """y -> R(θ) y (a rotation by θ per step): the core contract only."""

    theta: float = 0.3

    @property
    def dim(self):
        return 2

    @property
    def step_time(self):
        return 1.0

    def step(self, y, k):
        c, s = jnp.cos(self.theta), jnp.sin(self.theta)
        return jnp.stack([c * y[0] - s * y[1], s * y[0] + c * y[1]]), jnp.asarray(0)


def test_the_core_contract_is_small_and_the_rest_are_capabilities():
    core = [n for n, v in vars(AbstractSystem).items()
            if not n.startswith("_") and (callable(v) or isinstance(v, property))
            and n not in ("has_contact", "block_stats", "stepper")]  # (the deprecated three)
    assert len(core) == 23
    for name in ("swing", "step_extremes", "plan_values", "sections_of_values",
                 "prewarm_after", "contact_block", "clearances", "solver"):
        assert not hasattr(AbstractSystem, name), name
    gear = gi.as_system(gj.Model())
    for cap in (gj.AbstractClearances, gj.AbstractObservable, gj.AbstractValueBatching,
                gj.AbstractSolved, gj.AbstractDeviceStepper):
        assert isinstance(gear, cap), cap.__name__
    assert not isinstance(gear, gj.AbstractRefinable)  # (the engine samples within a mesh)
    assert [c.name for c in gear.clearances] == ["mesh"]
    assert gi.contact_columns(gear) == ("forward", "lost", "back")
    fs = gj.ForcedSystem(lambda t, y, a: jnp.stack([y[1], -y[0]]), 2 * np.pi)
    assert isinstance(fs, gj.AbstractObservable) and isinstance(fs, gj.AbstractRefinable)
    assert not isinstance(fs, gj.AbstractClearances)


def test_a_core_only_system_gets_the_defaults_of_the_seam():
    rot = Rotation()
    y = jnp.array([[1.0, 0.0], [0.0, 2.0]])
    y1, st, contact, impacts = gi.contact_block(rot, y, 0, 5)
    c, s = np.cos(1.5), np.sin(1.5)
    np.testing.assert_allclose(np.asarray(y1), [[c, s], [-2 * s, 2 * c]], atol=1e-14)
    assert np.all(np.asarray(st) == gj.Status.OK)
    assert np.all(np.isnan(np.asarray(contact))) and contact.shape == (2, 3)
    # no observable declared: the first state component, sampled at the step ends
    x = np.cos(0.3 * np.arange(6))
    assert float(gi.swing(rot, y[:1], 0, 6)[0]) == pytest.approx(0.5 * (x.max() - x.min()))
    with pytest.raises(TypeError, match="AbstractClearances"):
        gi.require(rot, gj.AbstractClearances, "this analysis")
    assert gi.plan_values([rot, rot]) == ([[0, 1]], None)
    assert gi.sections_of_values([rot], 1, None, y, 0, 2) is None


def test_the_members_the_core_no_longer_has_keep_working_with_a_warning():
    gear = gi.as_system(gj.Model())
    y = jnp.array([[1.2, 0.1]])
    with pytest.warns(DeprecationWarning, match="block_stats"):
        old = gear.block_stats(y, 0, 4)
    new = gi.contact_block(gear, y, 0, 4)
    for a, b in zip(old, new):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.warns(DeprecationWarning, match="has_contact"):
        assert gear.has_contact and not _quiet(lambda: Rotation().has_contact)


def _quiet(fn):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return fn()


def test_a_setter_is_a_path_and_a_value_object():
    assert Setter(("args", "F")) == Setter(("args", "F"))
    assert hash(Setter(("kappa", 0))) == hash(Setter(("kappa", 0)))
    fs = gj.ForcedSystem(lambda t, y, a: jnp.stack([y[1], a["F"] - y[0]]), 2 * np.pi,
                         {"F": 0.5})
    base, setter, p0 = gi.parameter_setter(fs, "F")
    assert setter == Setter(("args", "F")) and p0 == 0.5
    # traced: the derivative of the set value is 1, and nothing else moved
    g = jax.grad(lambda p: setter(base, p).args["F"] * 3.0)(2.0)
    assert float(g) == 3.0
    m = gj.Model(kappa=(0.2, 0.1), phi=(0.0, 0.0))
    base, setter, p0 = gi.parameter_setter(m, "kappa2")
    assert setter == Setter(("kappa", 1)) and p0 == pytest.approx(0.1)
    out = setter(base, jnp.asarray(0.4))
    np.testing.assert_allclose(np.asarray(out.kappa), [0.2, 0.4])
    assert eqx.tree_equal(setter(base, jnp.asarray(0.1)).phi, base.phi)
