"""gj.RunnerSettings: one settings object for the basins' runner (issue 35). Bad fields
named with their value and what is allowed; the flat keywords of before still work, with a
DeprecationWarning, and give the same fates bit for bit; a flat keyword and settings= for
the same run refused; results record the settings they ran with."""

import warnings

import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj


# the constructed system of tests/test_basins.py (attractors (±1, 0), basins split along
# x = 0.4 v²), on the same grid and settings: the same compiled programs
def _toy(t, y, a):
    c, s = a
    X = y[0] - c * y[1] ** 2
    dv = -y[1]
    return jnp.stack([s * (X - X ** 3) + 2 * c * y[1] * dv, dv])


TOY = gj.ForcedSystem(_toy, 1.0, (jnp.asarray(0.4), jnp.asarray(1.0)), steps_per_period=8,
                      name="toy")
GRID = dict(x=(-1.5, 1.5, 24), v=(-1.2, 1.2, 20))
SETTINGS = gj.RunnerSettings(batch=256, discover_meshes=12)


@pytest.mark.parametrize("field, value, allowed", [
    ("section", "mega", "one of ['macro', 'micro']"),
    ("start", -1, "integer >= 0"),
    ("batch", 0, "integer >= 1"),
    ("batch", 2.5, "integer >= 1"),
    ("max_meshes", 0, "integer >= 1"),
    ("discover_meshes", "100", "integer >= 1"),
    ("stop_after", (2, 0), "two integers >= 1"),
    ("stop_after", 3, "two integers >= 1"),
    ("n_keep", 1, "integer >= 2"),
    ("match_tol", -0.1, "positive number"),
    ("match_tol", float("nan"), "positive number"),
    ("chaos_steps", 8, "integer >= 16"),
    ("lyapunov_meshes", 10, "integer >= 20"),
    ("attractor_cell", 0.0, "positive number"),
    ("cell", True, "positive number"),
    ("step_tol", -1e-9, "None (the system's own solver) or a positive number"),
])
def test_a_bad_field_names_the_field_the_value_and_what_is_allowed(field, value, allowed):
    with pytest.raises(ValueError) as err:
        gj.RunnerSettings(**{field: value})
    msg = str(err.value)
    assert f"RunnerSettings.{field}" in msg and repr(value) in msg and allowed in msg
    with pytest.raises(ValueError, match=f"RunnerSettings.{field}"):
        gj.RunnerSettings().replace(**{field: value})


def test_settings_are_frozen_and_round_trip_through_json():
    s = gj.RunnerSettings(section="micro", start=3, batch=512, stop_after=[3, 5], n_keep=80,
                          match_tol=0.1, step_tol=None, max_meshes=2000.0)
    assert s.stop_after == (3, 5) and s.max_meshes == 2000 and isinstance(s.max_meshes, int)
    with pytest.raises(AttributeError):
        s.batch = 1
    assert gj.RunnerSettings.from_json(s.to_json()) == s
    assert gj.RunnerSettings.from_attrs({"runner_settings": s.to_json()}) == s
    assert s.to_dict()["stop_after"] == [3, 5]
    with pytest.raises(ValueError, match="no field"):
        gj.RunnerSettings.from_dict({**s.to_dict(), "speed": 1})
    with pytest.raises(ValueError, match="runner_settings"):
        gj.RunnerSettings.from_attrs({})


@pytest.fixture(scope="module")
def toy_pair():
    """The basins of the toy by flat keywords (as before) and by settings=."""
    with pytest.warns(DeprecationWarning) as rec:
        old = gj.basins(TOY, **GRID, batch=256, discover_meshes=12, max_meshes=400)
    new = gj.basins(TOY, **GRID, max_meshes=400, settings=SETTINGS)
    return old, new, [str(w.message) for w in rec if w.category is DeprecationWarning]


def test_flat_knobs_warn_and_give_the_same_fates_bit_for_bit(toy_pair):
    old, new, msgs = toy_pair
    assert len(msgs) == 1
    assert "basins" in msgs[0] and "settings=gj.RunnerSettings(batch=..., discover_meshes=...)" \
        in msgs[0] and "max_meshes" not in msgs[0]  # a plain keyword: no warning
    np.testing.assert_array_equal(old["basin"].values, new["basin"].values)
    np.testing.assert_array_equal(old["steps"].values, new["steps"].values)
    np.testing.assert_array_equal(old["points_x"].values, new["points_x"].values)
    assert old.attrs["settings"] == new.attrs["settings"]
    # the run is the toy's: two P-1 attractors, at (±1, 0)
    np.testing.assert_allclose(np.sort(new["points_x"].values[:, 0]), [-1.0, 1.0], atol=1e-6)


def test_results_record_the_settings_they_ran_with(toy_pair):
    old, new, _ = toy_pair
    want = SETTINGS.replace(max_meshes=400)
    assert gj.RunnerSettings.from_attrs(new.attrs) == want
    assert gj.RunnerSettings.from_attrs(old) == want
    # saved and loaded, the settings come back equal
    rng = np.random.default_rng(3)
    ics = np.stack([rng.uniform(-1.5, 1.5, 300), rng.uniform(-1.0, 1.0, 300)], 1)
    fr = gj.basin_fractions(TOY, ics, max_meshes=400, settings=SETTINGS.replace(cell=0.03))
    assert gj.RunnerSettings.from_attrs(fr) == want.replace(cell=0.03)


def test_a_knob_given_twice_is_refused_and_an_unknown_one_is_a_type_error():
    with pytest.raises(ValueError, match="discover_meshes=.*settings="):
        gj.basins(TOY, **GRID, settings=SETTINGS, discover_meshes=12)
    # a plain keyword that contradicts a field the settings changed
    with pytest.raises(ValueError, match="max_meshes=400 contradicts settings.max_meshes=500"):
        gj.basin_fractions(TOY, np.zeros((4, 2)), max_meshes=400,
                           settings=SETTINGS.replace(max_meshes=500))
    with pytest.raises(TypeError, match="unexpected keyword argument 'discover_mesh'"):
        gj.basins(TOY, **GRID, discover_mesh=12)
    # a knob the function never took as a keyword stays a TypeError (basins has no cell)
    with pytest.raises(TypeError, match="unexpected keyword argument 'cell'"):
        gj.basins(TOY, **GRID, cell=0.1)
    with pytest.raises(TypeError, match="unexpected keyword argument 'batch'"):
        gj.operating_map(TOY, {"a": [1.0], "b": [1.0]}, batch=64)
    with pytest.raises(ValueError, match="settings must be a gj.RunnerSettings"):
        gj.basins(TOY, **GRID, settings={"batch": 256})


def test_a_plain_keyword_sets_a_field_the_settings_left_at_its_default():
    from gearjax._analyses.basins.settings import settings_from

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # plain keywords and settings= warn nothing
        s = settings_from(SETTINGS, {}, "basins", section="micro", max_meshes=700,
                          step_tol=None)
        assert s == SETTINGS.replace(section="micro", max_meshes=700, step_tol=None)
        # keywords at their defaults leave the settings' values
        fine = SETTINGS.replace(section="micro", max_meshes=700, step_tol=1e-7)
        assert settings_from(fine, {}, "basins", section="macro", max_meshes=3000,
                             step_tol=1e-9) == fine
        assert settings_from(None, {}, "basins", section="macro", max_meshes=3000,
                             step_tol=1e-9) == gj.RunnerSettings()
    with pytest.raises(ValueError, match="step_tol=1e-08 contradicts settings.step_tol=1e-07"):
        settings_from(fine, {}, "basins", step_tol=1e-8)


def test_shocks_take_the_attractors_settings_or_refuse_another_section(toy_pair):
    _, new, _ = toy_pair
    with pytest.raises(ValueError, match="settings.section = 'micro'.*allowed: section='macro'"):
        gj.shock_robustness(TOY, new, 0, settings=gj.RunnerSettings(section="micro"))
    with pytest.raises(ValueError, match="settings.start = 2.*allowed: start=0"):
        gj.recovery_time(TOY, new, [0.1], 0, settings=gj.RunnerSettings(start=2))
    with pytest.raises(TypeError, match="unexpected keyword argument 'discover_meshes'"):
        gj.shock_robustness(TOY, new, 0, discover_meshes=10)


def test_a_shock_study_records_the_attractors_settings_resolved(toy_pair):
    import json

    from gearjax._analyses.basins import resolve_settings
    from gearjax._systems.base import as_system

    _, new, _ = toy_pair
    rec = gj.recovery_time(TOY, new, [0.05], 0, max_meshes=40)
    got = gj.RunnerSettings.from_attrs(rec)
    # the runner's settings of the attractor's result, n_keep and batch filled in: they
    # resolve to the same runner settings again
    assert got == SETTINGS.replace(max_meshes=400, n_keep=64)
    again = resolve_settings(got, as_system(TOY), 0).__dict__
    assert again == {k: (tuple(v) if isinstance(v, list) else v)
                     for k, v in json.loads(new.attrs["settings"]).items()}
