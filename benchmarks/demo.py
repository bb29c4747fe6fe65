"""The demo's wall time as a new user sees it (run by hand, not in the suite).

    python benchmarks/demo.py

Each run is `gearjax demo` in a fresh process; "cold" runs start from an empty compilation
cache (a new user's first run), "warm" ones reuse the cache the cold run left. Baseline, in
the same run: the same demo with the identification computed after the rest
(``--sequential``) instead of in a thread alongside it. Target (issue 14): under 2 minutes
cold on the 2-core CPU.
"""

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run(out, cache, *extra):
    env = dict(os.environ, XDG_CACHE_HOME=str(cache), GEARJAX_PROGRESS="0")
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "gearjax._io.cli", "demo", "--out", str(out),
                           *extra],
                          env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if proc.returncode:
        sys.exit(proc.stdout + proc.stderr)
    return wall, json.loads((Path(out) / "summary.json").read_text())


def main():
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name, extra in (("threaded (default)", ()),
                            ("sequential (baseline)", ("--sequential",))):
            cache = tmp / f"cache-{len(rows)}"
            cold, s = run(tmp / "cold", cache, *extra)
            warm, _ = run(tmp / "warm", cache, *extra)
            rows.append((name, cold, warm, s["seconds"]))
    print(f"{'demo':24s} {'cold [s]':>9s} {'warm [s]':>9s}   parts (cold run)")
    for name, cold, warm, parts in rows:
        print(f"{name:24s} {cold:9.1f} {warm:9.1f}   {parts}")
    print(f"ratio sequential / threaded, cold: {rows[1][1] / rows[0][1]:.2f}x; warm: "
          f"{rows[1][2] / rows[0][2]:.2f}x")
    print(f"cold threaded demo: {rows[0][1]:.1f} s (target < 120 s)")


if __name__ == "__main__":
    main()
