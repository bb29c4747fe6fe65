"""The benchmarks' cold child process: the script itself run again in a fresh process with an
empty compilation cache (so its figure includes compilation), its JSON answer returned
(`cold_child`, the parent's side; `answer`, the child's)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile


def cold_child(script, kind, *args):
    """``python script --child kind JSON(args)`` with an empty GEARJAX_CACHE_DIR: the last
    line of its output, parsed as JSON."""
    env = dict(os.environ)
    env["GEARJAX_CACHE_DIR"] = tempfile.mkdtemp(prefix="gjcache_")
    out = subprocess.run([sys.executable, script, "--child", kind, json.dumps(args)], env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def answer(child, handlers):
    """The child's side of `cold_child`: ``child`` is ``--child``'s (kind, JSON arguments);
    prints ``handlers[kind](*arguments)`` as JSON (the last line the parent reads)."""
    kind, args = child
    print(json.dumps(handlers[kind](*json.loads(args))))
