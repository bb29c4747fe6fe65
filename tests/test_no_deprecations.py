"""The project's own callers give the basins' runner its settings as `gj.RunnerSettings`,
not by the flat keywords that are deprecated (docs/basins.md, "Runner settings"): a path of
ours run with DeprecationWarnings as errors, in a real subprocess (the warning filters of
the suite's own process are pytest's), exits cleanly."""

import os
import subprocess
import sys


def test_cli_basins_runs_with_deprecation_warnings_as_errors(tmp_path):
    # --start and --batch: knobs the command gave gj.basins as flat keywords before
    cmd = [sys.executable, "-W", "error::DeprecationWarning", "-m", "gearjax", "basins",
           "--x", "-2", "4", "4", "--v", "-2", "2", "4", "--start", "1", "--batch", "16",
           "--max-meshes", "300", "--out", str(tmp_path / "out")]
    env = dict(os.environ, MPLBACKEND="Agg", GEARJAX_CPU_DEVICES="1")
    p = subprocess.run(cmd, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "DeprecationWarning" not in p.stderr, p.stderr[-3000:]
    assert (tmp_path / "out" / "basins.npz").stat().st_size > 0
