"""Attractors tracked across a parameter (issue 12): gj.track_attractors against brute-force
bifurcation diagrams from other initial states, the dendrogram figure, save/load, bad input.

Preset perfect_p2 (r = 1) has a stable P-1 up to its period doubling at Ω = 1.8831 and a
P-2 born at a fold at Ω = 1.2255 (docs/continuation.md); the tracker must report the P-2's
birth between the values around the fold and the P-1's death between the values around the
doubling, and the diagrams must agree."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj

M = gj.presets.perfect_p2().nondim()


@pytest.fixture(scope="module")
def birth():
    return gj.track_attractors(M, "Omega", [1.16, 1.2, 1.24], ics=64)


@pytest.fixture(scope="module")
def death():
    return gj.track_attractors(M, "Omega", [1.8, 1.84, 1.92], ics=64)


def _labels_by_brute_force(value, seed):
    """Labels reached from 96 random states of another seed, long transient: the reference."""
    rng = np.random.default_rng(seed)
    x0 = float(M.Fm) + 1.0
    ics = np.stack([rng.uniform(x0 - 3, x0 + 3, 96), rng.uniform(-2, 2, 96)], 1)
    ds = gj.bifurcation(M, "Omega", [value], ics=ics, n_transient=600, n_keep=16)
    return set(ds["label"].values[0].tolist())


def _events(tr, kind):
    return [e for e in json.loads(tr.attrs["events"]) if e["type"] == kind]


def test_birth_of_the_p2_between_the_values_around_its_fold(birth):
    born = _events(birth, "birth")
    assert len(born) == 1 and born[0]["label"] == "P-2"
    assert (born[0]["previous"], born[0]["param"]) == (1.2, 1.24)
    g = born[0]["attractor"]
    assert not birth["present"].values[:2, g].any() and birth["present"].values[2, g]
    assert birth["fraction"].values[2, g] > 0
    # the P-1 keeps its identity at all three values
    p1 = [a for a in range(birth.sizes["attractor"]) if birth["label"].values[0, a] == "P-1"]
    assert len(p1) == 1 and birth["present"].values[:, p1[0]].all()
    # brute force from other states confirms: no P-2 at 1.2, a P-2 at 1.24
    assert "P-2" not in _labels_by_brute_force(1.2, 7)
    assert "P-2" in _labels_by_brute_force(1.24, 7)
    # fractions of the fixed states: attractors + diverged + unresolved = 1 at every value
    tot = np.nansum(birth["fraction"].values, axis=1) + birth["diverged_fraction"].values \
        + birth["unresolved_fraction"].values
    np.testing.assert_allclose(tot, 1.0, atol=1e-12)


def test_death_of_the_p1_between_the_values_around_its_period_doubling(death):
    died = [e for e in _events(death, "death") if e["label"] == "P-1"]
    assert len(died) == 1 and (died[0]["param"], died[0]["next"]) == (1.84, 1.92)
    g = died[0]["attractor"]
    assert death["present"].values[:2, g].all() and not death["present"].values[2, g]
    # the P-2 lives on across all three values, with the whole basin after the death
    p2 = [a for a in range(death.sizes["attractor"])
          if death["present"].values[:, a].all() and death["label"].values[0, a] == "P-2"]
    assert len(p2) == 1 and death["fraction"].values[2, p2[0]] > 0.9
    # a merger: the P-1's seeds (unstable beyond the doubling) land on the P-2, which the
    # P-2's own seeds continue; the P-1 dies there, merged into it
    assert died[0]["merged_into"] == p2[0]
    assert "P-1" in _labels_by_brute_force(1.84, 11)
    assert "P-1" not in _labels_by_brute_force(1.92, 11)
    # fates: every fixed state is on a present attractor, diverged or unresolved
    fate = death["fate"].values
    for i in range(3):
        ok = fate[i] < 0
        ok |= np.isin(fate[i], np.nonzero(death["present"].values[i])[0])
        assert ok.all()


def test_dendrogram_figure_and_round_trip(birth, death, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for variable in ("amplitude", "x_mean"):
        ax = gj.plot.dendrogram(death, variable=variable)
        assert len(ax.collections) >= 2  # one line per attractor alive at two values
        plt.close(ax.figure)
    with pytest.raises(ValueError, match="variable must be one of"):
        gj.plot.dendrogram(birth, variable="lyapunov")
    path = gj.save(death, tmp_path / "track.npz")
    back = gj.load(path)
    for name in ("present", "label", "fraction", "amplitude", "fate", "points_x"):
        np.testing.assert_array_equal(back[name].values, death[name].values)
    assert json.loads(back.attrs["events"]) == json.loads(death.attrs["events"])


def test_amplitude_is_the_dte_half_range_of_the_attractor(birth):
    # the P-1 at Ω = 1.16: half the peak-to-peak x̄ of one period, from gj.simulate
    a = [a for a in range(birth.sizes["attractor"]) if birth["label"].values[0, a] == "P-1"][0]
    y = np.array([birth["points_x"].values[0, a, 0], birth["points_v"].values[0, a, 0]])
    tr = gj.simulate(M.replace(Omega=1.16), y, 1, samples_per_mesh=512)
    x = np.asarray(tr.x)
    want = 0.5 * (x.max() - x.min())
    assert birth["amplitude"].values[0, a] == pytest.approx(want, rel=1e-3)  # 64 samples per mesh


@pytest.mark.parametrize("kw, match", [
    (dict(param="nope"), "unknown param 'nope'"),
    (dict(values=[]), "values is empty"),
    (dict(ics=8, grid=((0, 1, 4), (0, 1, 4))), "ics or grid, not both"),
    (dict(seeds=-1), "seeds must be an integer >= 0"),
    (dict(match_distance=0.0), "match_distance must be a positive number"),
    (dict(grid=((0, 1, 4),)), r"grid must be \(\(x_lo"),
    (dict(ics=np.zeros((4, 3))), r"ics must be a number of random states or an array \(B, 2\)"),
    (dict(section="both"), "section must be one of"),
])
def test_bad_input_is_refused_with_a_named_error(kw, match):
    args = dict(param="Omega", values=[1.2])
    args.update(kw)
    param, values = args.pop("param"), args.pop("values")
    with pytest.raises(ValueError, match=match):
        gj.track_attractors(M, param, values, **args)


def test_forced_system_needs_explicit_states():
    duff = gj.ForcedSystem(lambda t, y, a: jnp.array([y[1], -0.1 * y[1] - y[0] - y[0] ** 3
                                                      + a["F"] * jnp.cos(a["w"] * t)]),
                           2 * np.pi / 1.2, {"F": 0.3, "w": 1.2}, steps_per_period=64)
    with pytest.raises(ValueError, match="a ForcedSystem needs explicit initial states"):
        gj.track_attractors(duff, "F", [0.3], ics=16)
    with pytest.raises(ValueError, match="key of its args"):
        gj.track_attractors(duff, "zeta", [0.3], ics=np.zeros((4, 2)))


def test_cli_dendrogram_writes_data_figure_and_summary(tmp_path, capsys):
    from gearjax._io import cli as _cli

    out = tmp_path / "d"
    rc = _cli.main(["dendrogram", "--preset", "perfect_p2", "--start", "1.16", "--stop", "1.24",
                    "--num", "3", "--ics", "64", "--no-sweep", "--out", str(out)])
    assert rc == 0
    for name in ("tracking.npz", "events.json", "dendrogram.png", "summary.txt"):
        assert (out / name).stat().st_size > 0
    tr = gj.load(out / "tracking.npz")
    assert [e["type"] for e in json.loads((out / "events.json").read_text())] == ["birth"]
    assert "P-2): birth between 1.2 and 1.24" in (out / "summary.txt").read_text()
    assert tr.attrs["kind"] == "tracking"
    # bad input: a named error and exit status 2
    capsys.readouterr()
    assert _cli.main(["dendrogram", "--start", "1.0", "--stop", "1.2", "--num", "1",
                      "--out", str(tmp_path / "x")]) == 2
    assert "--num must be >= 2 values, got 1" in capsys.readouterr().err
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({"start": 1.0, "stop": 1.2, "colour": "red"}))
    assert _cli.main(["dendrogram", "--config", str(cfg), "--out", str(tmp_path / "y")]) == 2
    assert "unknown key(s) ['colour']" in capsys.readouterr().err


def test_cli_continue_refuses_bad_input(tmp_path, capsys):
    from gearjax._io import cli as _cli

    assert _cli.main(["continue", "--out", str(tmp_path)]) == 2
    assert "--stop is required" in capsys.readouterr().err
    assert _cli.main(["continue", "--stop", "2", "--period", "0", "--out", str(tmp_path)]) == 2
    assert "--period must be >= 1" in capsys.readouterr().err
    assert _cli.main(["continue", "--stop", "2", "--param", "omega_m", "--out", str(tmp_path)]) == 2
    assert "param 'omega_m'" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_continue_writes_branches_with_both_doublings(tmp_path):
    from gearjax._io import cli as _cli

    out = tmp_path / "c"
    assert _cli.main(["continue", "--start", "1.2", "--stop", "2.3", "--ds-max", "0.1",
                      "--doublings", "--max-points", "120", "--out", str(out)]) == 0
    events = json.loads((out / "events.json").read_text())
    pd = sorted(e["param"] for e in events if e["branch"] == 0 and e["type"] == "period-doubling")
    assert len(pd) == 2 and abs(pd[0] - 1.88314402) < 1e-6 and abs(pd[1] - 2.10639238) < 1e-6
    b1 = gj.load(out / "branch_1.npz")
    assert b1.attrs["n"] == 2 and (out / "branches.png").stat().st_size > 0
    folds = [e["param"] for e in events if e["branch"] in (1, 2) and e["type"] == "fold"]
    assert min(abs(f - 1.2255031) for f in folds) < 1e-6


def test_the_seeds_wave_adds_an_attractor_the_fixed_states_miss(death):
    # Ω = 1.8: P-1 and P-2 coexist. Fixed states on the P-2 alone find only the P-2 in the
    # first wave; seeds on the P-1 (as from the previous value) add it in the second.
    from gearjax._analyses.basins import resolve_settings
    from gearjax._analyses.tracking import _with_seeds, value_fates
    from gearjax._systems.base import as_system

    labels = list(death["label"].values[0])

    def pts(a):
        p = np.stack([death["points_x"].values[0, a], death["points_v"].values[0, a]], 1)
        return p[np.isfinite(p).all(1)]

    fixed, seeds = pts(labels.index("P-2")), pts(labels.index("P-1"))[:4]
    sys = as_system(M.replace(Omega=1.8),
                    gj.Solver(substeps=gj.auto_substeps(M.replace(Omega=1.8))))
    cfg = resolve_settings(gj.RunnerSettings(), sys, len(fixed) + 8 * 4)
    fate, cat_json = value_fates(sys, fixed, cfg, 0.02)
    assert [e["label"] for e in gj._analyses.basins.Catalogue.from_json(cat_json).items] == ["P-2"]
    assert (fate == 0).all()
    items = _with_seeds(sys, fixed, cfg, 0.02, cat_json, seeds)
    assert [e["label"] for e in items] == ["P-2", "P-1"]
    assert [e["label"] for e in _with_seeds(sys, fixed, cfg, 0.02, cat_json, [])] == ["P-2"]


# A linear 4-d system (issue 34): two masses, springs k to ground and KC between, damping
# C·K, mass 1 forced by F cos t; one attractor, the periodic steady state, at every k. Over
# k = 0.6 … 1.4 it crosses the first resonance (k = 1) and moves by more than
# match_distance between every two values (the tracker once made five identities of it).
KC, C, F = 1.5, 0.2, 1.0
KS = [0.6, 0.8, 1.0, 1.2, 1.4]


def _chain_field(t, y, a):
    K = jnp.array([[a["k"] + KC, -KC], [-KC, a["k"] + KC]])
    return jnp.concatenate([y[2:], -K @ y[:2] - C * K @ y[2:] + jnp.array([F, 0.0]) * jnp.cos(t)])


def _chain_response(k):
    """The closed form: x(t) = Re[X e^{it}], (K − I + i C K) X = (F, 0); (the complex
    amplitudes X, the state (x1, x2, v1, v2) at t = 0 mod 2π)."""
    K = np.array([[k + KC, -KC], [-KC, k + KC]])
    X = np.linalg.solve(K - np.eye(2) + 1j * C * K, np.array([F, 0.0]))
    return X, np.concatenate([X.real, (1j * X).real])


def test_a_moving_single_attractor_is_one_branch():
    from gearjax._analyses.tracking import _distance

    chain = gj.ForcedSystem(_chain_field, 2 * np.pi, {"k": KS[0]}, steps_per_period=64)
    steady = [_chain_response(k)[1] for k in KS]
    # the premise: every step moves the attractor by more than match_distance (0.3)
    assert min(_distance(a[None], b[None]) for a, b in zip(steady, steady[1:])) > 0.9
    ics = np.random.default_rng(0).normal(size=(16, 4))
    tr = gj.track_attractors(chain, "k", KS, ics=ics, max_meshes=600, batch=32)
    assert tr.sizes["attractor"] == 1 and tr["present"].values.all()
    assert json.loads(tr.attrs["events"]) == []
    assert (tr["label"].values == "P-1").all()
    np.testing.assert_array_equal(tr["fraction"].values[:, 0], 1.0)
    for i, k in enumerate(KS):
        np.testing.assert_allclose(tr["points"].values[i, 0, 0], steady[i], atol=1e-9)
        # the DTE amplitude of mass 1, 64 samples per period: between |X1| cos(π/64) and |X1|
        X1 = abs(_chain_response(k)[0][0])
        assert X1 * np.cos(np.pi / 64) - 1e-9 <= tr["amplitude"].values[i, 0] <= X1 + 1e-9


def test_identity_follows_the_seeds_and_distance_decides_between_candidates():
    from gearjax._analyses.tracking import _continue

    def item(*pts):
        return {"macro": np.array(pts, float)}

    prev = {0: np.array([[0.0, 0.0]]), 1: np.array([[5.0, 0.0]]), 2: np.array([[9.0, 9.0]])}
    frac = {0: 0.2, 1: 0.8, 2: 0.0}
    # the seeds of 0 and 1 both land on new attractor 0, beyond match_distance of either:
    # a merger, the nearer (1) goes on and 0 dies, merged into it; 2's one seed diverged:
    # it is matched by distance alone, to new attractor 1 next to it
    ids, merged = _continue(prev, frac, [item([6.0, 0.0]), item([9.1, 9.0])],
                            [0, 1, 2], [0, 0, -1], 0.3)
    assert ids == {0: 1, 1: 2} and merged == {0: 1}
    # equally near: the larger basin goes on, the smaller dies there
    ids, merged = _continue(prev, frac, [item([2.5, 0.0])], [0, 1], [0, 0], 0.3)
    assert ids == {0: 1} and merged == {0: 1}
    # one attractor's seeds split over two: the larger share is its continuation, the
    # other is new (no identity here: a birth)
    ids, merged = _continue({0: prev[0]}, frac, [item([1.0, 0.0]), item([-7.0, 0.0])],
                            [0, 0, 0], [1, 1, 0], 0.3)
    assert ids == {1: 0} and merged == {}
