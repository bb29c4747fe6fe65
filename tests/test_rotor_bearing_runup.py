"""Run-ups on the rotor–bearing pair: the pair's equations in the mesh phase (diffrax Dopri8,
every switch of every clearance located, gearjax/_core/phase_form.py) against the exact
clearance engine (another method: collocation tables and a switch search, itself checked
against scipy in test_rotor_bearing_engine.py) and the scipy reference at the mesh ends."""

import json

import numpy as np
import pytest
from rb_reference import rb_flow

import gearjax as gj
import gearjax.internal as gi


@pytest.fixture(scope="module")
def pair():
    return gj.presets.rotor_bearing("bearing_clearance").nondim()


def test_constant_speed_run_is_the_exact_engine(pair):
    """At a constant Ω the phase integrator's states are the engine's: at every mesh start
    (and scipy's), within the meshes (the engine's dense output), and the same located
    entries into contact per clearance."""
    sysm = gi.as_system(pair)
    Om = float(pair.mesh.Omega)
    y0 = np.asarray(pair.static_state()) + np.array([1.0, 0.2, -0.2, 0.5, 0.1, -0.1])
    n, spm = 4, 8
    ys, taus, sides, imp = sysm.speed_run(lambda tau: Om + 0.0 * tau, n, y0, 0, spm, 1e-11,
                                          1e-13)
    assert ys.shape == (n, spm, 6) and sides.shape == (n, spm, 3) and imp.shape == (n, 3)
    T = 2 * np.pi / Om
    assert np.max(np.abs(taus - (np.arange(n * spm) * T / spm).reshape(n, spm))) < 1e-12
    it = gj.iterate(pair, y0, n)
    assert np.max(np.abs(np.asarray(it.y)[:-1] - ys[1:, 0])) < 1e-8
    assert np.array_equal(np.asarray(it.impacts), imp)
    assert imp[:, 1:].sum() > 0  # the bearings do impact here
    dense = np.asarray(sysm.dense(y0, 0, n, spm))
    assert np.max(np.abs(dense - ys)) < 1e-8
    for k in range(1, n):  # scipy at the mesh ends
        ref = np.asarray(rb_flow(pair, y0, 0, k))
        assert np.max(np.abs(ref - ys[k, 0])) < 1e-8


def test_run_up_on_the_pair(pair):
    """gj.run_up through the seam: the speed runs from the start to the end, and every
    clearance has its own contact statistics and impacts."""
    ds = gj.run_up(pair, omega=(1.3, 1.5), rate=1e-3, n_transient=50, spm=8)
    assert float(ds["Omega"][0]) == pytest.approx(1.3, abs=1e-9)
    assert 1.45 < float(ds["Omega"][-1]) <= 1.5
    for name in ("mesh", "bearing_p", "bearing_g"):
        assert f"{name}_impacts" in ds and f"{name}_contact_loss" in ds
    assert np.all(np.isfinite(ds["x"].values))
    assert int(ds["bearing_p_impacts"].sum()) > 0
    assert isinstance(json.loads(ds.attrs["jumps"]), list)
    assert set(ds["x"].dims) == {"mesh", "sample"}


@pytest.mark.slow
def test_cli_commands_take_the_rotor_bearing_preset(tmp_path):
    """`gearjax bifurcation` and `gearjax runup` with a rotor–bearing preset, each a real
    process that exits 0 with its data and figure."""
    import subprocess
    import sys

    runs = {"bif": ["bifurcation", "--preset", "bearing_clearance", "--param", "Omega",
                    "--start", "1.3", "--stop", "1.5", "--num", "3", "--ics", "2",
                    "--n-transient", "100", "--n-keep", "8"],
            "ru": ["runup", "--preset", "bearing_clearance", "--start", "1.3", "--stop", "1.5",
                   "--rates", "2e-3"]}
    for name, args in runs.items():
        out = tmp_path / name
        proc = subprocess.run([sys.executable, "-m", "gearjax", *args, "--out", str(out)],
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert list(out.glob("*.png")) and list(out.glob("*.npz"))
    ds = gj.load(tmp_path / "bif" / "bifurcation.npz")
    assert "contact_bearing_p.free" in ds and ds["y"].shape[-1] == 6
