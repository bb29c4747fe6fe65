"""A program whose last call is a long-running public call exits with 0 (issue 22).

The suite's long-lived processes cannot see exit-time faults (XLA aborts the process when
the interpreter is finalised while a background thread compiles), so each case is a short
script run as a real subprocess with an empty compilation cache of its own. The scripts run
two at a time (the machine's cores).
"""

import os
import subprocess
import sys
import textwrap

import pytest

_HEAD = """
import numpy as np, gearjax as gj
m = gj.presets.perfect_p2().nondim()
rng = np.random.default_rng(0)
"""

# each script's last statement is the call under test
SCRIPTS = {
    "bifurcation": """
        ds = gj.bifurcation(m, "Fm", np.geomspace(0.01, 1.0, 20), ics=rng.uniform(-2, 3, (12, 2)),
                            n_transient=300, n_keep=64)
        print("done", ds["label"].shape)""",
    "sweep": """
        ds = gj.sweep(m, "Omega", np.linspace(1.6, 1.8, 3), n_transient=40, n_keep=8)
        print("done")""",
    "basins": """
        ds = gj.basins(gj.presets.bistable(), x=(-2.0, 4.0, 6), v=(-2.0, 2.0, 6), max_meshes=400)
        print("done")""",
    "basin_fractions": """
        ds = gj.basin_fractions(m.replace(Omega=1.7), rng.uniform(-2, 3, (16, 2)), max_meshes=400)
        print("done")""",
    "track_attractors": """
        ds = gj.track_attractors(m, "Omega", [1.6, 1.7], seeds=4, max_meshes=400)
        print("done")""",
    "continue_orbit": """
        z = np.zeros
        lin = gj.Model(Zp=21, Zg=26, Omega=0.8, zeta=0.05, Fm=8.0, kappa=(0.0,), e=(0.5,),
                       delta_p=z(21), delta_g=z(26))
        H = 1 / (1 - 0.8**2 + 2j * 0.05 * 0.8)
        br = gj.continue_orbit(lin, np.array([9.0 + (0.5 * H).real, -0.8 * (0.5 * H).imag]),
                               "Omega", 0.9, ds=0.05, max_points=3)
        print("done")""",
    "fit": """
        pair = gj.GearPair(Zp=5, Zg=7, Fm=2000.0, omega_m=8000.0, stiffness_harmonics=(0.25,),
                           stiffness_phases=(0.3,), delta_p=np.zeros(5), delta_g=np.zeros(7))
        rec = gj.synthetic_record(pair, [float(pair.nondim().Fm) + 1.0, 0.0], 40, 8)
        fit = gj.fit(rec, pair.replace(stiffness_harmonics=(0.1,)),
                     free=("stiffness_harmonics", "stiffness_phases"), max_iterations=5)
        print("done")""",
}


def _run(items, tmp_path):
    procs = {}
    for name, body in items:
        env = dict(os.environ, GEARJAX_CACHE_DIR=str(tmp_path / f"cache-{name}"),
                   GEARJAX_CPU_DEVICES="1")
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        code = _HEAD + textwrap.dedent(body)
        procs[name] = subprocess.Popen([sys.executable, "-c", code], env=env, cwd=tmp_path,
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                       text=True)
    return {name: (p.wait(timeout=600), *p.communicate()) for name, p in procs.items()}


@pytest.mark.parametrize("pair", [("bifurcation", "sweep"), ("basins", "continue_orbit"),
                                  ("basin_fractions", "track_attractors"),
                                  pytest.param(("fit",), marks=pytest.mark.slow)],
                         ids="+".join)
def test_script_ending_in_a_long_call_exits_cleanly(pair, tmp_path):
    for name, (rc, out, err) in _run([(n, SCRIPTS[n]) for n in pair], tmp_path).items():
        assert "FATAL" not in err and "terminate called" not in err, (name, err[-2000:])
        assert rc == 0, (name, rc, err[-2000:])
        assert "done" in out, (name, out)
        assert (tmp_path / f"cache-{name}").is_dir()  # the empty cache it was given
