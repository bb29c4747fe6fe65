"""Bad input across the public API is refused with an error that names the argument, the
value given and what is allowed (issue 14). Every case fails in validation, before any
compilation, so the table is cheap."""

import os
import subprocess
import sys

import numpy as np
import pytest

import gearjax as gj
from gearjax._io import cli as _cli

M = gj.presets.perfect_p2().nondim()
P = gj.presets.perfect_p2()
Y = np.array([1.5, 0.0])
ORBIT = gj.PeriodicOrbit(y=Y, n=1, steps=1, start=0, residual=0.0, converged=True, iterations=0)


def _field(t, y, a):
    return np.stack([y[1], -y[0]])


# (id, call, exception, a regex that must match the message: the argument and the value)
CASES = [
    # constructors
    ("Model Omega", lambda: gj.Model(Omega=-1.0), ValueError, r"Omega must be > 0, got -1\.0"),
    ("Model zeta", lambda: gj.Model(zeta=float("nan")), ValueError, r"zeta must be finite.*nan"),
    ("Model Zp", lambda: gj.Model(Zp=0), ValueError, r"Zp \(number of teeth\).*integer.*got 0"),
    ("Model Zp float", lambda: gj.Model(Zp=2.5), ValueError, r"Zp .*positive integer, got 2\.5"),
    ("Model kappa", lambda: gj.Model(kappa=(1.5,)), ValueError,
     r"kappa = \[1\.5\].*negative.*allowed"),
    ("Model delta_p", lambda: gj.Model(delta_p=np.zeros(3)), ValueError,
     r"delta_p must have one entry per tooth \(Zp = 21\), got shape \(3,\)"),
    ("Model r", lambda: gj.Model(r=5), ValueError, r"r = 5 does not match.*period 1"),
    ("Model b", lambda: gj.Model(b=0.0), ValueError, r"b must be > 0 m, got 0\.0"),
    ("Model.replace field", lambda: M.replace(omega=1.0), ValueError,
     r"unknown Model field\(s\) \['omega'\]; allowed: \[.*'Omega'"),
    ("Model.replace Omega", lambda: M.replace(Omega=-2.0), ValueError,
     r"Omega must be > 0, got -2\.0"),
    ("Model.replace zeta", lambda: M.replace(zeta=-0.1), ValueError,
     r"zeta must be >= 0, got -0\.1"),
    ("Model.replace Fm", lambda: M.replace(Fm=float("inf")), ValueError, r"Fm must be finite.*inf"),
    ("GearPair backlash", lambda: P.replace(backlash=-1e-6), ValueError,
     r"backlash must be > 0 m.*got -1e-06"),
    ("GearPair field", lambda: P.replace(foo=1), ValueError,
     r"unknown GearPair field\(s\) \['foo'\]; allowed: \[.*'omega_m'"),
    ("Solver switch", lambda: gj.Solver(switch="fast"), ValueError,
     r"switch must be 'exact' or 'smooth', got 'fast'"),
    ("Solver substeps", lambda: gj.Solver(substeps=0), ValueError,
     r"substeps must be a positive integer or None, got 0"),
    ("Solver bound", lambda: gj.Solver(bound=-1), ValueError, r"bound must be > 0, got -1"),
    ("ForcedSystem period", lambda: gj.ForcedSystem(_field, -1.0, {}), ValueError,
     r"period must be a positive finite number, got -1\.0"),
    ("ForcedSystem field", lambda: gj.ForcedSystem("f", 1.0, {}), TypeError,
     r"field must be a function \(t, y, args\).*got str"),
    ("presets", lambda: gj.presets.get("nope"), ValueError,
     r"unknown preset 'nope'; available: \[.*'seed'"),
    ("combination_period", lambda: gj.combination_period(np.zeros(0), np.zeros(3)), ValueError,
     r"delta_p and delta_g must have one entry per tooth"),
    ("mesh_errors n", lambda: gj.mesh_errors(np.zeros(3), np.zeros(4), -1), ValueError,
     r"n must be an integer >= 0, got -1"),
    # engine
    ("iterate y0", lambda: gj.iterate(M, np.zeros(3), 5), ValueError,
     r"y0 must be a state .* \(2,\) or a batch \(B, 2\); got shape \(3,\)"),
    ("iterate model", lambda: gj.iterate("model", Y, 5), TypeError,
     r"model must be a gj\.Model.*got str"),
    ("iterate n", lambda: gj.iterate(M, Y, -1), ValueError,
     r"n \(number of meshes\) must be a positive integer, got -1"),
    ("simulate n", lambda: gj.simulate(M, Y, 0), ValueError,
     r"n_meshes must be a positive integer, got 0"),
    # sections
    ("poincare scale", lambda: gj.poincare(M, Y, 10, 10, "meso"), ValueError,
     r"scale must be 'micro' or 'macro', got 'meso'"),
    ("poincare n_keep", lambda: gj.poincare(M, Y, 10, 0), ValueError,
     r"n_keep must be an integer >= 1, got 0"),
    ("classify lyapunov", lambda: gj.classify(M, Y, 10, 10, lyapunov="maybe"), ValueError,
     r"lyapunov must be True, False or 'aperiodic', got 'maybe'"),
    ("classify n_transient", lambda: gj.classify(M, Y, -5, 10), ValueError,
     r"n_transient must be an integer >= 0, got -5"),
    # stability
    ("lyapunov per", lambda: gj.lyapunov_spectrum(M, Y, 100, per="mesh"), ValueError,
     r"per must be 'time' or 'iteration', got 'mesh'"),
    ("lyapunov renormalise_every", lambda: gj.lyapunov_spectrum(M, Y, 100, renormalise_every=7),
     ValueError, r"renormalise_every \(7\) must divide n_periods \(100\)"),
    ("lyapunov n_exponents", lambda: gj.lyapunov_spectrum(M, Y, 100, n_exponents=3), ValueError,
     r"n_exponents must be <= the state dimension 2, got 3"),
    ("lyapunov y0", lambda: gj.lyapunov_spectrum(M, np.zeros((2, 3)), 100), ValueError,
     r"y0 must have shape \(2,\) or \(B, 2\); got \(2, 3\)"),
    ("shooting n", lambda: gj.find_periodic_orbit(M, Y, 0), ValueError,
     r"n must be an integer >= 1, got 0"),
    ("shooting tol", lambda: gj.find_periodic_orbit(M, Y, 1, tol=0), ValueError,
     r"tol must be > 0, got 0"),
    ("shooting max_iter", lambda: gj.find_periodic_orbit(M, Y, 1, max_iter=0), ValueError,
     r"max_iter must be an integer >= 1, got 0"),
    # bifurcation, sweeps
    ("bifurcation param", lambda: gj.bifurcation(M, "omega", [1.0]), ValueError,
     r"unknown param 'omega' for a Model; allowed: \['Omega'"),
    ("bifurcation values", lambda: gj.bifurcation(M, "Omega", []), ValueError,
     r"values is empty: give at least one parameter value"),
    ("bifurcation values nan", lambda: gj.bifurcation(M, "Omega", [1.0, float("nan")]), ValueError,
     r"values must be finite; got \[nan\]"),
    ("bifurcation scale", lambda: gj.bifurcation(M, "Omega", [1.0], scale="meso"), ValueError,
     r"scale must be 'micro' or 'macro', got 'meso'"),
    ("bifurcation ics shape", lambda: gj.bifurcation(M, "Omega", [1.0], ics=np.zeros((3, 3))),
     ValueError, r"ics must be .* an array \(B, 2\); got shape \(3, 3\)"),
    ("bifurcation ics count", lambda: gj.bifurcation(M, "Omega", [1.0], ics=0), ValueError,
     r"ics must be >= 1 initial conditions, got 0"),
    ("bifurcation system", lambda: gj.bifurcation("x", "Omega", [1.0]), TypeError,
     # (issue 35: the message names any system and the registered families, not two classes)
     # (issue 36: the rotor–bearing families are registered too)
     r"system must be a gj\.AbstractSystem .* registered family \(a gj\.Model, a "
     r"gj\.GearPair, a gj\.RotorBearing, a gj\.RotorBearingPair\), got str"),
    ("with_parameter", lambda: gj.with_parameter(M, "kappa0", 0.1), ValueError,
     r"unknown param 'kappa0' for a Model; allowed: \[.*'kappa<n>'"),
    ("sweep direction", lambda: gj.sweep(M, "Omega", [1.0, 1.1], "sideways"), ValueError,
     r"direction must be 'up', 'down' or 'both', got 'sideways'"),
    # basins, tracking, continuation
    ("basins method", lambda: gj.basins(M, x=(0, 1, 4), v=(0, 1, 4), method="magic"), ValueError,
     r"method must be one of \['brute', 'cell'\], got 'magic'"),
    ("basins x range", lambda: gj.basins(M, x=(1, 0, 4), v=(0, 1, 4)), ValueError,
     r"x: lo must be < hi, got lo = 1, hi = 0"),
    ("basins x points", lambda: gj.basins(M, x=(0, 1, 1), v=(0, 1, 4)), ValueError,
     r"x: n must be an integer >= 2 grid points, got 1"),
    ("basins section", lambda: gj.basins(M, x=(0, 1, 4), v=(0, 1, 4), section="meso"), ValueError,
     r"section must be one of \['macro', 'micro'\], got 'meso'"),
    ("track seeds", lambda: gj.track_attractors(M, "Omega", [1.0, 1.1], seeds=-1), ValueError,
     r"seeds must be an integer >= 0.*got -1"),
    ("track match_distance", lambda: gj.track_attractors(M, "Omega", [1.0, 1.1], match_distance=0),
     ValueError, r"match_distance must be a positive number.*got 0"),
    ("continue ds", lambda: gj.continue_orbit(M, ORBIT, "Omega", 2.0, ds=-0.1), ValueError,
     r"ds must be a positive number, got -0\.1"),
    # records and files
    ("synthetic_record pair", lambda: gj.synthetic_record(M, Y, 8), TypeError,
     r"pair must be a gj\.GearPair, got Model"),
    ("synthetic_record quantity", lambda: gj.synthetic_record(P, Y, 8, quantity="tte"), ValueError,
     r"quantity must be 'dte' or 'te', got 'tte'"),
    ("load_record path", lambda: gj.load_record("/nonexistent/te.csv", omega_m=100.0), ValueError,
     r"path '/nonexistent/te\.csv' does not exist"),
    ("save format", lambda: gj.save(None, "/tmp/x", format="csv"), ValueError,
     r"format must be 'npz' or 'netcdf'.*got 'csv'"),
    ("load path", lambda: gj.load("/nonexistent/run.npz"), FileNotFoundError,
     r"no such file: '/nonexistent/run\.npz'"),
    ("load nc not hdf5", lambda: gj.load(_text_file("x.nc")), ValueError,
     r"'.*x\.nc' is not a gearjax result file: a \.nc result is NetCDF-4.*b'hello wo'"),
    # issue 22: inputs that were let through
    ("classify y0 nan", lambda: gj.classify(M, np.array([np.nan, 0.0])), ValueError,
     r"y0 must be finite \(no NaN or infinity\), got \[nan, 0\.0\]"),
    ("lyapunov y0 inf", lambda: gj.lyapunov_spectrum(M, np.array([1.0, np.inf]), 100), ValueError,
     r"y0 must be finite \(no NaN or infinity\), got \[1\.0, inf\]"),
    ("shooting y0 nan", lambda: gj.find_periodic_orbit(M, np.array([np.nan, 0.0]), 1),
     ValueError, r"y0 must be finite.*nan"),
    ("continue orbit nan", lambda: gj.continue_orbit(M, np.array([np.nan, 0.0]), "Omega", 2.0),
     ValueError, r"orbit must be finite \(no NaN or infinity\), got \[nan, 0\.0\]"),
    ("sweep y0 nan", lambda: gj.sweep(M, "Omega", [1.0, 1.1], y0=np.array([0.0, np.nan])),
     ValueError, r"y0 must be finite.*nan"),
    ("GearPair zeta str", lambda: gj.GearPair(zeta="0.05"), ValueError,
     r"zeta must be a real number or array of reals, got '0\.05' \(str\)"),
    ("GearPair Fm bool", lambda: gj.GearPair(Fm=True), ValueError,
     r"Fm must be a real number or array of reals, got True \(bool\)"),
    ("Model Omega str", lambda: gj.Model(Omega="2"), ValueError,
     r"Omega must be a real number or array of reals, got '2' \(str\)"),
    ("GearPair delta_p str", lambda: P.replace(delta_p=["0"] * 21), ValueError,
     r"delta_p must be a real number or array of reals, got \['0'"),
]


def _text_file(name):
    import tempfile

    path = os.path.join(tempfile.mkdtemp(), name)
    with open(path, "w") as fh:
        fh.write("hello world")
    return path


@pytest.mark.parametrize("call, exc, match", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_refused_by_name(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


def test_the_table_covers_the_api():
    assert len(CASES) >= 40
    assert len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize("argv, match", [
    (["bifurcation", "--preset", "nope", "--param", "Omega", "--start", "1", "--stop", "2"],
     "unknown preset 'nope'; available: ["),
    (["bifurcation", "--param", "Omega", "--num", "0", "--start", "1", "--stop", "2"],
     "--num must be >= 1, got 0"),
    (["bifurcation", "--param", "Omeg", "--start", "1", "--stop", "2"],
     "unknown param 'Omeg' for a Model; allowed: ['Omega'"),
    (["dendrogram", "--start", "1.0", "--stop", "1.2", "--num", "1"],
     "--num must be >= 2 values, got 1"),
    (["dendrogram", "--stop", "1.2"], "--start is required"),
    (["demo", "--sweep-points", "1"], "--sweep-points must be 0 (none) or >= 2, got 1"),
    (["demo", "--basin-points", "-4"], "--basin-points must be 0 (none) or >= 2, got -4"),
    (["demo", "--cycles", "0"], "--cycles must be >= 1, got 0"),
    (["demo", "--preset", "nope"], "unknown preset 'nope'"),
    (["basins", "--config", "nowhere.toml"], "--config 'nowhere.toml': no such file"),
], ids=["preset", "bifurcation num", "bifurcation param", "dendrogram num", "dendrogram start",
        "demo sweep points", "demo basin points", "demo cycles", "demo preset", "config file"])
def test_cli_bad_input_is_one_clear_line(argv, match, tmp_path, capsys):
    rc = _cli.main(argv + ["--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and match in err


@pytest.mark.parametrize("command, data", [("bifurcation", "bifurcation.npz"),
                                           ("basins", "basins.npz"), ("continue", "branch_J.npz"),
                                           ("dendrogram", "tracking.npz")])
def test_cli_help_says_what_is_written(command, data):
    # a real process: the installed command's entry point (`_cli.run`) and argparse's exit
    res = subprocess.run([sys.executable, "-m", "gearjax._io.cli", command, "--help"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    text = " ".join(res.stdout.split())
    assert data in text and "--format {npz,nc}" in text and "NetCDF-4" in text


def test_cli_format_choice_is_refused_by_name(capsys):
    with pytest.raises(SystemExit) as exc:
        _cli.main(["bifurcation", "--param", "Omega", "--start", "1", "--stop", "2",
                   "--format", "csv"])
    assert exc.value.code == 2
    assert "argument --format: invalid choice: 'csv' (choose from" in capsys.readouterr().err
