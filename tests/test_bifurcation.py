"""Bifurcation diagrams and sweeps (issue 6)."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj
from gearjax._io import cli as _cli

ICS = np.array([[1.5, 0.0], [3.0, 0.0], [0.0, 0.5], [-1.0, 1.0]])
CLI_ARGS = ["bifurcation", "--preset", "perfect_p2", "--param", "Omega", "--start", "1.9",
            "--stop", "2.1", "--num", "4", "--ics", "4", "--n-transient", "100", "--chunk", "2"]


@pytest.fixture(scope="module")
def p2():
    return gj.presets.perfect_p2().nondim()


@pytest.fixture(scope="module")
def diagram(p2):
    return gj.bifurcation(p2, "Omega", [1.7, 2.0, 2.2], ics=ICS, n_transient=300, n_keep=64)


def test_labels_match_classify_point_by_point(p2, diagram):
    # several values share one engine call, each with its own substeps: the same labels and
    # (to rounding: one vmapped program instead of one per value) the same points as
    # gj.classify value by value with that value's solver
    assert diagram["x"].shape == (3, 4, 64) and diagram.attrs["param"] == "Omega"
    for i, Om in enumerate([1.7, 2.0, 2.2]):
        m = p2.replace(Omega=Om)
        mo = gj.classify(m, jnp.asarray(ICS), solver=gj.Solver(substeps=gj.auto_substeps(m)))
        assert list(diagram["label"].values[i]) == list(mo.label)
        np.testing.assert_allclose(diagram["x"].values[i], mo.points[..., 0], rtol=0, atol=1e-11)
        np.testing.assert_allclose(diagram["contact_lost"].values[i], mo.contact[:, 1], rtol=0,
                                   atol=1e-12)
    # the diagram sees the coexistence at 1.7 (P-1 and P-2), P-2 alone at 2.0, P-1 at 2.2
    assert set(diagram["label"].values[0]) == {"P-1", "P-2"}
    assert set(diagram["label"].values[1]) == {"P-2"} and set(diagram["label"].values[2]) == {"P-1"}


def test_wide_range_groups_values_by_substeps(p2, diagram):
    # Ω = 0.6 and 0.65 need 16 substeps per mesh, 1.5–2.2 need 8: two groups, two engine
    # calls, and each value's points are those of its own solver (not the smallest Ω's).
    # (The 8-substep group has the fixture's shape, so it reuses its compiled program.)
    vals = [0.6, 0.65, 1.5, 2.0, 2.2]
    subs = [gj.auto_substeps(p2.replace(Omega=v)) for v in vals]
    assert subs == [16, 16, 8, 8, 8]
    ds = gj.bifurcation(p2, "Omega", vals, ics=ICS, n_transient=300, n_keep=64, lyapunov=False)
    for i in (0, 2):
        m = p2.replace(Omega=vals[i])
        sec = gj.poincare(m, ICS, 300, 64, solver=gj.Solver(substeps=subs[i]))
        np.testing.assert_allclose(ds["x"].values[i], sec.points[..., 0], rtol=0, atol=1e-11)
    # the values the fixture shares come out the same in either call
    np.testing.assert_array_equal(ds["x"].values[3:], diagram["x"].values[1:])
    # an explicit solver is used for every value (and then all values share one group)
    fixed = gj.Solver(substeps=64)
    models = [p2.replace(Omega=v) for v in vals]
    assert gj._analyses.bifurcation._value_solvers(models, fixed) == [fixed] * 5
    systems, chunks, n_max = gj._analyses.bifurcation._plan(models, ICS, fixed)
    assert [c for c, _ in chunks] == [[0, 1, 2, 3, 4]] and n_max == 64
    systems, chunks, n_max = gj._analyses.bifurcation._plan(models, ICS, None)
    assert [c for c, _ in chunks] == [[0, 1], [2, 3, 4]] and n_max == 16


def test_si_parameter_equals_nondimensional(p2, diagram):
    pair = gj.presets.perfect_p2()
    wn = pair.omega_n
    si = gj.bifurcation(pair, "omega_m", [1.7 * wn, 2.0 * wn, 2.2 * wn], ics=ICS)
    np.testing.assert_array_equal(si["label"].values, diagram["label"].values)
    np.testing.assert_allclose(si["x"].values, diagram["x"].values, atol=1e-9)


def test_saved_result_reads_back_equal(diagram, tmp_path):
    path = gj.save(diagram, tmp_path / "diagram.npz")
    back = gj.load(path)
    assert back.identical(diagram) or back.equals(diagram)
    for name in diagram.data_vars:
        np.testing.assert_array_equal(back[name].values, diagram[name].values)
    assert back.attrs == diagram.attrs


def test_netcdf_round_trip_readable_by_plain_xarray(diagram, tmp_path):
    import xarray as xr

    nc = gj.save(diagram, tmp_path / "diagram.nc")
    assert nc.suffix == ".nc"
    back = gj.load(nc)
    for name in list(diagram.data_vars) + list(diagram.coords):
        np.testing.assert_array_equal(back[name].values, diagram[name].values, err_msg=name)
        assert back[name].dims == diagram[name].dims
    assert back.attrs == diagram.attrs
    with xr.open_dataset(nc, engine="h5netcdf") as plain:  # any xarray user
        np.testing.assert_array_equal(plain["x"].values, diagram["x"].values)
        assert plain.attrs["gearjax_saved_by"] == gj.__version__
        assert json.loads(plain.attrs["system"])["type"] == "Model"
    # the format can also be named; a bad one is refused
    assert gj.save(diagram, tmp_path / "other", format="netcdf").name == "other"
    with pytest.raises(ValueError, match="format must be 'npz' or 'netcdf'"):
        gj.save(diagram, tmp_path / "x", format="csv")


def test_newer_or_foreign_files_are_refused_by_name(diagram, tmp_path):
    import xarray as xr

    from gearjax._io.files import FILE_FORMAT

    p = gj.save(diagram, tmp_path / "d.npz")
    with np.load(p, allow_pickle=False) as z:
        items = {k: z[k] for k in z.files}
    meta = json.loads(str(items["__meta__"]))
    meta["attrs"]["gearjax_file_format"] = FILE_FORMAT + 1
    items["__meta__"] = np.asarray(json.dumps(meta))
    np.savez(tmp_path / "newer.npz", **items)
    with pytest.raises(ValueError, match=f"file format {FILE_FORMAT + 1}.*upgrade gearjax"):
        gj.load(tmp_path / "newer.npz")
    nc = gj.save(diagram, tmp_path / "d.nc")
    with xr.open_dataset(nc, engine="h5netcdf") as f:
        ds = f.load()
    ds.attrs["gearjax_file_format"] = FILE_FORMAT + 1
    ds.to_netcdf(tmp_path / "newer.nc", engine="h5netcdf")
    with pytest.raises(ValueError, match="upgrade gearjax"):
        gj.load(tmp_path / "newer.nc")
    xr.Dataset({"a": ("t", np.zeros(3))}).to_netcdf(tmp_path / "foreign.nc", engine="h5netcdf")
    with pytest.raises(ValueError, match="not a gearjax result"):
        gj.load(tmp_path / "foreign.nc")
    np.savez(tmp_path / "foreign.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="not a gearjax result"):
        gj.load(tmp_path / "foreign.npz")
    np.save(tmp_path / "pickled.npy", np.array([{"a": 1}], dtype=object))  # needs a pickle
    with pytest.raises(ValueError, match="not a gearjax result"):
        gj.load(tmp_path / "pickled.npy")
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(ValueError, match="not a gearjax result"):
        gj.load(tmp_path / "text.npz")
    with pytest.raises(FileNotFoundError, match="no such file"):
        gj.load(tmp_path / "missing.npz")


def test_sweeps_agree_where_unique_and_show_hysteresis(p2, tmp_path):
    vals = np.linspace(1.6, 2.3, 15)
    ds = gj.sweep(p2, "Omega", vals, "both")
    up, down = ds["label"].sel(direction="up").values, ds["label"].sel(direction="down").values
    for i, Om in enumerate(vals):
        if 1.92 <= Om <= 2.06 or Om >= 2.16:  # one attractor only (bifurcation diagram above)
            assert up[i] == down[i]
            a = np.sort(ds["x"].sel(direction="up").values[i])
            b = np.sort(ds["x"].sel(direction="down").values[i])
            np.testing.assert_allclose(a, b, atol=1e-7)
    # run-up stays on P-1 and run-down on P-2 where both coexist: a hysteresis interval
    hyst = json.loads(ds.attrs["hysteresis"])
    assert any(lo <= 1.65 and hi >= 1.8 for lo, hi in hyst)
    assert json.loads(ds.attrs["jumps_up"])  # the jump from P-1 to P-2 on the way up
    back = gj.load(gj.save(ds, tmp_path / "sweep"))
    np.testing.assert_array_equal(back["amplitude"].values, ds["amplitude"].values)


def test_bad_params_and_ranges_are_clear_errors(p2):
    with pytest.raises(ValueError, match="unknown param 'omega_m'.*SI name"):
        gj.bifurcation(p2, "omega_m", [1.0])
    with pytest.raises(ValueError, match="unknown param 'Omega'.*nondim"):
        gj.bifurcation(gj.presets.perfect_p2(), "Omega", [1.0])
    with pytest.raises(ValueError, match="values is empty"):
        gj.bifurcation(p2, "Omega", [])
    with pytest.raises(ValueError, match="direction"):
        gj.sweep(p2, "Omega", [1.0, 2.0], "sideways")
    with pytest.raises(ValueError, match="Omega"):  # the model's own check names the field
        gj.bifurcation(p2, "Omega", [-1.0])


def test_parameter_kinds(p2):
    m = gj.with_parameter(p2, "kappa2", 0.1)  # a new harmonic is added with phase 0
    assert np.allclose(np.asarray(m.kappa), [0.3, 0.1]) and np.asarray(m.phi).shape == (2,)
    seed = gj.presets.seed().nondim()
    assert gj.with_parameter(seed, "pitch_scale", 0.0).r == 1
    np.testing.assert_allclose(np.asarray(gj.with_parameter(seed, "pitch_scale", 2.0).delta_p),
                               2 * np.asarray(seed.delta_p))
    assert gj.with_parameter(gj.presets.seed(), "backlash", 40e-6).b == pytest.approx(20e-6)


def test_cli_bifurcation_writes_data_and_figure_and_reuses_chunks(tmp_path):
    out = tmp_path / "bif"
    args = CLI_ARGS + ["--out", str(out)]
    assert _cli.main(args) == 0
    ds = gj.load(out / "bifurcation.npz")
    assert ds["x"].shape[:2] == (4, 4) and (out / "bifurcation.png").stat().st_size > 0
    assert sorted(p.name for p in (out / "chunks").glob("chunk_*")) == \
        ["chunk_0000.npz", "chunk_0001.npz"]
    # a second run reuses the finished chunks (as after Ctrl-C) and gives the same data
    assert _cli.main(args) == 0
    assert gj.load(out / "bifurcation.npz").equals(ds)
    cfg = tmp_path / "cfg.json"
    cfg.write_text(json.dumps({"preset": "perfect_p2", "param": "Omega", "start": 2.0, "stop": 2.0,
                               "num": 1, "ics": 4, "n_transient": 50, "out": str(tmp_path / "c")}))
    assert _cli.main(["bifurcation", "--config", str(cfg)]) == 0
    toml = tmp_path / "cfg.toml"  # the same run from a TOML file gives the same data
    toml.write_text('preset = "perfect_p2"\nparam = "Omega"\nstart = 2.0\nstop = 2.0\nnum = 1\n'
                    f'ics = 4\nn_transient = 50\nout = "{tmp_path / "t"}"\n')
    assert _cli.main(["bifurcation", "--config", str(toml)]) == 0
    assert gj.load(tmp_path / "t" / "bifurcation.npz").equals(
        gj.load(tmp_path / "c" / "bifurcation.npz"))
    cfg.write_text(json.dumps({"param": "Omega", "colour": "red"}))
    assert _cli.main(["bifurcation", "--config", str(cfg)]) == 2
    assert _cli.main(["bifurcation", "--preset", "perfect_p2", "--param", "speed", "--start", "1",
                      "--stop", "2", "--out", str(tmp_path / "d")]) == 2


def test_cli_interrupt_keeps_finished_chunks(tmp_path, monkeypatch):
    # the second chunk is interrupted (as by Ctrl-C): the first is kept and written out
    real = gj.bifurcation
    calls = {"n": 0}

    def interrupted(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(gj, "bifurcation", interrupted)
    out = tmp_path / "bif"
    args = CLI_ARGS + ["--out", str(out)]
    assert _cli.main(args) == 130
    part = gj.load(out / "bifurcation.npz")
    assert part["x"].shape[0] == 2 and part.attrs["complete"] == 0
    assert sorted(p.name for p in (out / "chunks").glob("chunk_*")) == ["chunk_0000.npz"]
    monkeypatch.setattr(gj, "bifurcation", real)
    assert _cli.main(args) == 0  # the rerun finishes the rest
    full = gj.load(out / "bifurcation.npz")
    assert full["x"].shape[0] == 4 and full.attrs["complete"] == 1
