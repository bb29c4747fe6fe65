"""The command line: the demo, reports, bad input, resume after Ctrl-C."""

import json
import os
from pathlib import Path

import pytest

import gearjax as gj
from gearjax import _cli

ROOT = Path(__file__).resolve().parent.parent


def test_demo_writes_report(tmp_path):
    out = tmp_path / "demo"
    rc = _cli.main(["demo", "--out", str(out), "--cycles", "2", "--transient-cycles", "1",
                    "--bifurcation-points", "3", "--basin-points", "10"])
    assert rc == 0
    for name in ("demo.png", "identification.png", "bifurcation.png", "basins.png", "fit.png",
                 "summary.txt", "summary.json"):
        assert (out / name).stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["r"] == 546 == gj.presets.seed().r
    assert summary["Omega"] == pytest.approx(1.0)
    frac = summary["contact_fraction"]
    assert sum(frac.values()) == pytest.approx(1.0, abs=1e-9)
    assert summary["contact_loss_fraction"] == frac["lost"]
    assert summary["status"] == "ok"
    # the classifier's verdict is in the report: the seed case is N-1 (p = r = 546)
    assert summary["motion"]["label"] == "N-1" and summary["motion"]["micro_period"] == 546
    assert "N-1" in (out / "summary.txt").read_text()
    assert "P-1" in (out / "summary.txt").read_text().split("basins")[1]
    # the identification example finds the damaged tooth (pinion tooth 7)
    assert summary["fit_damaged_tooth"]["worst_pinion_tooth"] == 7
    assert summary["fit_damaged_tooth"]["converged"]
    labels = {k.split("#")[0] for k in summary["basins_bistable"]}
    assert {"P-1", "P-2"} <= labels
    diag = gj.load(out / "bifurcation.npz")
    assert diag["label"].shape == (3, 2) and diag.attrs["param"] == "Omega"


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
                    "12", "--v", "-1.5", "1.5", "10", "--batch", "256", "--out", str(out)])
    assert rc == 0 and (gj.load(out / "basins.npz")["basin"].values == ds["basin"].values).all()
    rc = _cli.main(["basins", "--x", "1", "1", "12", "--out", str(tmp_path / "c")])
    assert rc == 2 and "lo must be < hi" in capsys.readouterr().err


def test_cli_resumes_after_a_real_sigint(tmp_path):
    """A running `gearjax bifurcation` gets SIGINT once its first chunk is on disk: it keeps
    the finished chunks and says so; the same command again computes only the rest, and the
    result equals an uninterrupted run's."""
    import signal
    import subprocess
    import sys
    import time

    import numpy as np

    cmd = [sys.executable, "-c", "import sys; from gearjax._cli import main; sys.exit(main(sys.argv[1:]))",
           "bifurcation", "--param", "Omega", "--start", "1.6", "--stop", "2.2", "--num", "12",
           "--ics", "4", "--n-transient", "200", "--n-keep", "16", "--chunk", "1"]
    env = {**os.environ, "GEARJAX_CPU_DEVICES": "1"}
    out = tmp_path / "run"
    proc = subprocess.Popen(cmd + ["--out", str(out)], env=env, stderr=subprocess.PIPE, text=True)
    chunks = out / "chunks"
    t0 = time.time()
    while not list(chunks.glob("chunk_*.npz")) and time.time() - t0 < 300 and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    kept = sorted(chunks.glob("chunk_*.npz"))
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted: keeping" in err and 1 <= len(kept) < 12
    stamps = {p.name: p.stat().st_mtime_ns for p in kept}
    again = subprocess.run(cmd + ["--out", str(out)], env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert len(list(chunks.glob("chunk_*.npz"))) == 12
    assert {p.name: p.stat().st_mtime_ns for p in kept} == stamps  # reused, not recomputed
    whole = tmp_path / "whole"
    assert _cli.main(cmd[3:] + ["--out", str(whole)]) == 0
    a, b = gj.load(out / "bifurcation.npz"), gj.load(whole / "bifurcation.npz")
    np.testing.assert_array_equal(a["x"].values, b["x"].values)
    np.testing.assert_array_equal(a["label"].values, b["label"].values)
    assert a.attrs["complete"] == 1
    # other settings into the same folder are refused, not mixed in
    bad = subprocess.run(cmd[:-6] + ["--ics", "8", "--n-transient", "200", "--n-keep", "16",
                                     "--chunk", "1", "--out", str(out)],
                         env=env, capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and "other settings" in bad.stderr
