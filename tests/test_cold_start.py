"""The cold first call of the brute force (issue 34): in a fresh process with an empty
compilation cache, the programs the call needs are compiled side by side — the device
program in a background thread while the candidates' window program compiles beside it —
and host arrays are transferred, never staged through small programs of their own (the
call used to compile some thirty of them, one after another, before the device program)."""

import json
import os
import subprocess
import sys
import textwrap

_CHILD = textwrap.dedent("""
    import json, threading, time
    import jax.monitoring
    import jax.numpy as jnp
    import numpy as np
    import gearjax as gj

    def duff(t, y, a):
        return jnp.stack([y[1], -0.15 * y[1] + y[0] - y[0] ** 3 + 0.2 * jnp.cos(t)])

    sysm = gj.ForcedSystem(duff, 2 * np.pi, None, steps_per_period=16, name="duffing")
    spans = []  # the programs compiled during the call
    def on_span(event, start, end, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            spans.append([kw.get("fun_name", "?"), start, end, threading.get_ident()])
    jax.monitoring.register_event_time_span_listener(on_span)
    ds = gj.basins(sysm, x=(-2.2, 2.2, 12), v=(-2.2, 2.2, 12), batch=36, max_meshes=600)
    print(json.dumps({"spans": spans, "main": threading.get_ident(),
                      "labels": sorted(ds["label"].values.tolist())}))
""")


def test_a_cold_brute_force_compiles_its_programs_side_by_side(tmp_path):
    env = dict(os.environ, GEARJAX_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("GEARJAX_COMPILATION_CACHE", None)
    out = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    # the two wells of the bistable Duffing oscillator
    assert res["labels"] == ["P-1", "P-1"]
    spans = {}
    for name, start, end, thread in res["spans"]:
        spans.setdefault(name.removeprefix("jit(").removesuffix(")"), []).append(
            (start, end, thread))
    # only the device program and the window program: no programs for host arrays
    assert sorted(spans) == ["advance", "window"], sorted(spans)
    assert len(spans["advance"]) == 1 and len(spans["window"]) == 1
    (a0, a1, a_thread), (w0, w1, _) = spans["advance"][0], spans["window"][0]
    # the device program compiled off the calling thread, the window program during it
    assert a_thread != res["main"]
    assert a0 < w1 and w0 < a1
