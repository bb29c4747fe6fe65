"""The command line: the demo, reports, bad input, resume after Ctrl-C."""

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

import gearjax as gj
from gearjax._io import cli as _cli

ROOT = Path(__file__).resolve().parent.parent


def test_demo_writes_report(tmp_path):
    """The demo at small sizes: every figure and file, the N-2 of the default preset on both
    sections, a sentence per result, the identification finding the damaged tooth."""
    out = tmp_path / "demo"
    rc = _cli.main(["demo", "--out", str(out), "--cycles", "4", "--sweep-points", "3",
                    "--basin-points", "10", "--dendrogram-ics", "4"])
    assert rc == 0
    for name in ("demo.png", "identification.png", "bifurcation.png", "basins.png",
                 "dendrogram.png", "fit.png", "sweep.nc", "basins.nc", "tracking.nc",
                 "summary.txt", "summary.json"):
        assert (out / name).stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["preset"] == "neighboring_p2" and summary["r"] == 21
    assert summary["Omega"] == pytest.approx(2.0)
    frac = summary["contact_fraction"]
    assert sum(frac.values()) == pytest.approx(1.0, abs=1e-9)
    assert summary["contact_loss_fraction"] == frac["lost"]
    assert summary["status"] == "ok"
    # neighbouring period-2 motion: p = 2r, two clusters of r points on Σ_μ
    mo = summary["motion"]
    assert (mo["label"], mo["micro_period"], mo["macro_period"], mo["n_clusters"]) == \
        ("N-2", 42, 2, 2)
    assert mo["cluster_sizes"] == [21, 21]
    # one sentence per result, each in summary.txt
    text = (out / "summary.txt").read_text()
    heads = ("Motion of preset", "Jump and hysteresis", "Coexisting attractors", "Dendrogram",
             "Identification")
    assert [s.split(":")[0].split(" (")[0] for s in summary["sentences"]] == [
        "Motion of preset 'neighboring_p2'", *heads[1:]]
    for s in summary["sentences"]:
        assert f"- {s}" in text
    assert "2 cluster(s) of 21, 21 points" in summary["sentences"][0]
    # the identification example finds the damaged tooth (pinion tooth 7)
    assert summary["fit_damaged_tooth"]["worst_pinion_tooth"] == 7
    assert summary["fit_damaged_tooth"]["converged"]
    # the saved results read back (NetCDF) and agree with the summary
    sw = gj.load(out / "sweep.nc")
    assert sw["label"].shape == (2, 3) and sw.attrs["param"] == "Omega"
    bds = gj.load(out / "basins.nc")
    assert bds["basin"].shape == (10, 10)
    assert {f"{lab}#{a}" for a, lab in enumerate(bds["label"].values)} == set(summary["basins"])
    tr = gj.load(out / "tracking.nc")
    assert tr.sizes["Omega"] == 3 and tr.sizes["ic"] == 4
    assert json.loads(tr.attrs["events"]) == summary["dendrogram_events"]


def test_demo_seed_preset(tmp_path):
    """``--preset seed`` keeps the seed table's case: N-1 with p = r = 546."""
    out = tmp_path / "seed"
    rc = _cli.main(["demo", "--out", str(out), "--preset", "seed", "--cycles", "2",
                    "--transient-cycles", "1", "--sweep-points", "0", "--basin-points", "0",
                    "--dendrogram-ics", "0", "--no-fit"])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["r"] == 546 == gj.presets.seed().r and summary["Omega"] == pytest.approx(1.0)
    assert summary["motion"]["label"] == "N-1" and summary["motion"]["micro_period"] == 546
    assert "N-1" in (out / "summary.txt").read_text()
    assert len(summary["sentences"]) == 1
    assert (out / "demo.png").stat().st_size > 0


@pytest.mark.slow
def test_demo_default_shows_every_phenomenon(tmp_path):
    """The demo as the README runs it (about 90 s): the run-up jumps N-1 → N-2, the run-down
    N-2 → N-1 at a lower Ω, with a hysteresis interval between them; the basin map holds the
    smooth N-1 (no contact loss) and the contact-losing N-2 side by side; the dendrogram
    has the N-2's birth and the N-1's death at the two jumps."""
    out = tmp_path / "demo"
    assert _cli.main(["demo", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    up = [(w, a, b) for w, a, b in s["sweep"]["jumps_up"] if (a, b) == ("N-1", "N-2")]
    down = [(w, a, b) for w, a, b in s["sweep"]["jumps_down"] if (a, b) == ("N-2", "N-1")]
    assert up and down and down[0][0] < up[0][0]
    hyst = [iv for iv in s["sweep"]["hysteresis"] if iv[1] - iv[0] > 0.3]
    assert hyst and down[0][0] <= hyst[0][0] and hyst[0][1] <= up[0][0]
    bds = gj.load(out / "basins.nc")
    big = np.asarray(bds["fraction"].values) > 0.1
    labels = set(np.asarray(bds["label"].values)[big].tolist())
    assert labels == {"N-1", "N-2"}
    lost = dict(zip(np.asarray(bds["label"].values)[big],
                    np.asarray(bds["contact_lost"].values)[big]))
    assert lost["N-1"] < 0.01 < 0.2 < lost["N-2"]
    ev = s["dendrogram_events"]
    births = [e["param"] for e in ev if e["type"] == "birth" and e["label"] == "N-2"]
    deaths = [e["param"] for e in ev if e["type"] == "death" and e["label"] == "N-1"]
    assert any(abs(b - down[0][0]) < 0.1 for b in births)
    assert any(abs(d - up[0][0]) < 0.1 for d in deaths)
    assert s["fit_damaged_tooth"]["worst_pinion_tooth"] == 7


def test_cli_bad_preset_is_a_clear_error(tmp_path, capsys):
    rc = _cli.main(["demo", "--out", os.fspath(tmp_path), "--preset", "nope"])
    assert rc == 2
    assert "nope" in capsys.readouterr().err


def test_cli_basins_writes_data_and_figure(tmp_path, capsys):
    out = tmp_path / "b"
    rc = _cli.main(["basins", "--preset", "bistable", "--param", "zeta", "0.05", "--x", "-1", "3.5",
                    "12", "--v", "-1.5", "1.5", "10", "--batch", "256", "--out", str(out)])
    assert rc == 0
    ds = gj.load(out / "basins.npz")
    assert ds["basin"].shape == (10, 12) and (out / "basins.png").stat().st_size > 0
    assert set(ds["label"].values.tolist()) >= {"P-1", "P-2"}
    assert list((out / "chunks").glob("chunk_*.npz"))
    # a rerun reads the finished chunk back and gives the same map
    rc = _cli.main(["basins", "--preset", "bistable", "--param", "zeta", "0.05", "--x", "-1", "3.5",
                    "12", "--v", "-1.5", "1.5", "10", "--batch", "256", "--out", str(out),
                    "--format", "nc"])
    assert rc == 0 and (gj.load(out / "basins.nc")["basin"].values == ds["basin"].values).all()
    with open(out / "basins.nc", "rb") as fh:  # NetCDF-4: an HDF5 file
        assert fh.read(4) == b"\x89HDF"
    rc = _cli.main(["basins", "--x", "1", "1", "12", "--out", str(tmp_path / "c")])
    assert rc == 2 and "lo must be < hi" in capsys.readouterr().err


def test_cli_resumes_after_a_real_sigint(tmp_path, capsys):
    """A running `gearjax bifurcation` gets SIGINT once its first chunk is on disk: it keeps
    the finished chunks and says so; the same command again computes only the rest, and the
    result equals an uninterrupted run's. (The interrupted run is a real process; the rerun
    and the reference run here, sharing one set of traced programs.)"""
    import signal
    import subprocess
    import sys
    import time

    import numpy as np

    # 24 one-value chunks of 3000 transient meshes each: the run lasts well beyond its first
    # chunk even with every program in the compilation cache (with 12 of 200 meshes a warm
    # run could finish between the first chunk and the signal)
    args = ["bifurcation", "--param", "Omega", "--start", "1.6", "--stop", "2.2", "--num", "24",
            "--ics", "4", "--n-transient", "3000", "--n-keep", "16", "--chunk", "1"]
    cmd = [sys.executable, "-c", "import sys; from gearjax._io.cli import main; "
                                 "sys.exit(main(sys.argv[1:]))",
           *args]
    env = {**os.environ, "GEARJAX_CPU_DEVICES": "1"}
    out = tmp_path / "run"
    # Ctrl-C as a user's shell delivers it: SIGINT at its default disposition in the child
    # (a parent that ignores SIGINT, as a pytest-xdist worker may, would pass SIG_IGN on,
    # and Python never turns an ignored SIGINT into KeyboardInterrupt)
    proc = subprocess.Popen(cmd + ["--out", str(out)], env=env, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    chunks = out / "chunks"
    t0 = time.time()
    while not list(chunks.glob("chunk_*.npz")) and time.time() - t0 < 300 and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    kept = sorted(chunks.glob("chunk_*.npz"))
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted: keeping" in err and 1 <= len(kept) < 24
    stamps = {p.name: p.stat().st_mtime_ns for p in kept}
    assert _cli.main(args + ["--out", str(out)]) == 0  # the same command again
    assert len(list(chunks.glob("chunk_*.npz"))) == 24
    assert {p.name: p.stat().st_mtime_ns for p in kept} == stamps  # reused, not recomputed
    whole = tmp_path / "whole"
    assert _cli.main(args + ["--out", str(whole)]) == 0
    a, b = gj.load(out / "bifurcation.npz"), gj.load(whole / "bifurcation.npz")
    np.testing.assert_array_equal(a["x"].values, b["x"].values)
    np.testing.assert_array_equal(a["label"].values, b["label"].values)
    assert a.attrs["complete"] == 1
    # other settings into the same folder are refused, not mixed in
    capsys.readouterr()
    assert _cli.main(args[:-8] + ["--ics", "8", "--n-transient", "3000", "--n-keep", "16",
                                  "--chunk", "1", "--out", str(out)]) == 2
    assert "other settings" in capsys.readouterr().err


def test_config_files_json_and_toml(tmp_path):
    """--config takes JSON or TOML; both give the same options; the command line wins;
    every bad value is refused with the key, the value and what is allowed."""
    toml = tmp_path / "run.toml"
    toml.write_text('preset = "perfect_p2"\nstart = 1.5\nstop = 2\nnum = 9\nics = 32\n'
                    'sweep = false\nout = "here"\n')
    js = tmp_path / "run.json"
    js.write_text(json.dumps({"preset": "perfect_p2", "start": 1.5, "stop": 2, "num": 9,
                              "ics": 32, "sweep": False, "out": "here"}))
    allowed = {"preset", "param", "start", "stop", "num", "ics", "seeds", "sweep", "branches",
               "out", "scheduler"}
    got = []
    for f in (toml, js):
        args = _cli._parse(["dendrogram", "--config", str(f), "--num", "7"])
        _cli._apply_config(args, allowed)
        got.append((args.preset, args.start, args.stop, args.num, args.ics, args.sweep, args.out))
    assert got[0] == got[1] == ("perfect_p2", 1.5, 2.0, 7, 32, False, "here")  # --num 7 wins
    bad = [('num = "many"', "num = 'many'", "must be an integer"),
           ("num = 2.5", "num = 2.5", "must be an integer"),
           ("sweep = 1", "sweep = 1", "must be true or false"),
           ("start = [1, 2]", "start = [1, 2]", "must be a number"),
           ("preset = 3", "preset = 3", "must be a string"),
           ("colour = 'red'", "unknown key(s) ['colour']", "allowed:"),
           ("num = ", "not valid TOML", "run.toml")]
    for line, what, allowed_text in bad:
        toml.write_text(line + "\n")
        args = _cli._parse(["dendrogram", "--config", str(toml)])
        with pytest.raises(ValueError) as err:
            _cli._apply_config(args, allowed)
        assert what in str(err.value) and allowed_text in str(err.value), str(err.value)
    # choices and lists of the basins command
    b_allowed = {"preset", "param", "x", "v", "method", "section", "start", "chunk", "out",
                 "max_meshes", "batch", "scheduler"}
    for text, what in (('method = "fast"', "allowed: ['brute', 'cell']"),
                       ("x = [-1, 3]", "must hold 3 values, got 2"),
                       ('param = [["zeta"]]', "must be a list of [NAME, VALUE] pairs")):
        toml.write_text(text + "\n")
        with pytest.raises(ValueError, match=re.escape(what)):
            _cli._apply_config(_cli._parse(["basins", "--config", str(toml)]), b_allowed)
    toml.write_text('param = [["zeta", 0.05]]\nx = [-1, 3.5, 12]\nmethod = "cell"\n')
    args = _cli._parse(["basins", "--config", str(toml)])
    _cli._apply_config(args, b_allowed)
    assert (args.param, args.x, args.method) == ([["zeta", 0.05]], [-1, 3.5, 12], "cell")
    for name, what in (("run.yaml", "must end in .json or .toml"), ("none.toml", "no such file")):
        if name == "run.yaml":
            (tmp_path / name).write_text("a: 1\n")
        with pytest.raises(ValueError, match=re.escape(what)):
            _cli._apply_config(_cli._parse(["basins", "--config", str(tmp_path / name)]), b_allowed)


def test_a_chunk_interrupted_inside_its_own_call_stops_the_run(tmp_path, monkeypatch):
    # Ctrl-C can land inside a chunk's gj.bifurcation after its values are done: the call
    # then returns them with complete = 0 instead of raising. That is an interruption of the
    # run (exit 130), and the incomplete chunk is not kept as finished
    real = _cli._bifurcation_piece
    calls = []

    def piece(*a, **k):
        ds = real(*a, **k)
        calls.append(1)
        if len(calls) == 2:
            ds.attrs["complete"] = 0
        return ds

    monkeypatch.setattr(_cli, "_bifurcation_piece", piece)
    args = ["bifurcation", "--preset", "perfect_p2", "--param", "Omega", "--start", "1.9",
            "--stop", "2.1", "--num", "4", "--ics", "4", "--n-transient", "60", "--chunk", "1",
            "--out", str(tmp_path / "run")]
    assert _cli.main(args) == 130
    assert len(list((tmp_path / "run" / "chunks").glob("chunk_*.npz"))) == 1


@pytest.mark.parametrize("command, analysis", [("basins", "basins"),
                                               ("dendrogram", "track_attractors"),
                                               ("map", "operating_map")])
def test_step_tol_is_checked_and_reaches_the_analysis(command, analysis, tmp_path, capsys,
                                                      monkeypatch):
    """--step-tol (and step_tol in a config file) on the commands that run basins: the
    analysis gets it (a number, None for 'none', the analyses' default 1e-9 when not given);
    a bad value is refused before any work, naming the option and the value."""
    import inspect

    assert "step_tol" in inspect.signature(getattr(gj, analysis)).parameters
    got = []

    def stub(*args, **kw):  # the analysis itself is not run: it is tested in its own files
        got.append(kw.get("step_tol", "not passed"))
        raise ValueError("stub analysis reached")

    monkeypatch.setattr(gj, analysis, stub)
    argv = [command, "--out", str(tmp_path / "out")]
    if command == "dendrogram":
        argv += ["--start", "1.8", "--stop", "2.0", "--num", "2"]
    cfg = tmp_path / "run.toml"
    cfg.write_text("step_tol = 1e-7\n")
    for extra in (["--step-tol", "1e-6"], ["--step-tol", "none"], [], ["--config", str(cfg)],
                  ["--config", str(cfg), "--step-tol", "2e-8"]):
        assert _cli.main(argv + extra) == 2
        assert "stub analysis reached" in capsys.readouterr().err
    assert got == [1e-6, None, 1e-9, 1e-7, 2e-8]
    for bad in ("0", "-1e-9", "nan", "inf", "fine"):
        assert _cli.main(argv + [f"--step-tol={bad}"]) == 2
        err = capsys.readouterr().err
        assert "--step-tol must be a positive number" in err and repr(bad) in err, err
    cfg.write_text("step_tol = true\n")
    assert _cli.main(argv + ["--config", str(cfg)]) == 2
    assert "--step-tol must be a positive number" in capsys.readouterr().err
    assert len(got) == 5  # nothing ran for the bad values
