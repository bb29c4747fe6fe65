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


class Timeline:
    """Where a cold call's seconds go, from JAX's monitoring events (jax.monitoring): the
    trace, the lowering to MLIR and the XLA compilation (or the persistent cache's load) of
    every program, named, with the thread it ran on. Start it before the call
    (`start`); `report` gives the breakdown of the window (t0, t1) of ``time.time()``."""

    _EVENTS = {"/jax/core/compile/jaxpr_trace_duration": "trace",
               "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
               "/jax/core/compile/backend_compile_duration": "compile"}

    def __init__(self):
        self.spans = []  # (stage, program, start, end, thread)

    def start(self):
        import threading

        import jax.monitoring

        def on_span(event, start, end, **kw):
            stage = self._EVENTS.get(event)
            if stage:
                name = str(kw.get("fun_name", "?")).removeprefix("jit(").removesuffix(")")
                self.spans.append((stage, name, start, end, threading.get_ident()))

        jax.monitoring.register_event_time_span_listener(on_span)
        return self

    def report(self, t0, t1, main_thread):
        """{"programs": [[name, trace, lower, compile, count, background]...] (the largest
        first; a trace nested in another program's trace is counted there), "small":
        [count, seconds] of programs under 0.1 s in all, "busy": seconds of the window
        inside any trace, lowering or compile, "main_busy": of those on the calling thread
        (the rest of the window: the run and the host's own work)}."""
        spans = [s for s in self.spans if s[2] >= t0 and s[3] <= t1]
        top = [s for s in spans if not any(o is not s and o[0] == "trace" == s[0] and o[4] == s[4]
                                           and o[2] <= s[2] and s[3] <= o[3]
                                           and o[3] - o[2] > s[3] - s[2]
                                           for o in spans)]
        progs = {}
        for stage, name, a, b, th in top:
            p = progs.setdefault(name, {"trace": 0.0, "lower": 0.0, "compile": 0.0, "n": 0,
                                        "bg": False})
            p[stage] += b - a
            p["n"] += stage == "compile"
            p["bg"] |= th != main_thread
        rows = sorted(([k, v["trace"], v["lower"], v["compile"], v["n"], v["bg"]]
                       for k, v in progs.items()),
                      key=lambda r: -(r[1] + r[2] + r[3]))
        big = [r for r in rows if r[1] + r[2] + r[3] >= 0.1]
        small = [r for r in rows if r[1] + r[2] + r[3] < 0.1]
        return {"programs": big, "small": [sum(r[4] for r in small),
                                           sum(r[1] + r[2] + r[3] for r in small)],
                "busy": _union([(s[2], s[3]) for s in top]),
                "main_busy": _union([(s[2], s[3]) for s in top if s[4] == main_thread])}


def _union(iv):
    """Total length of the union of intervals."""
    total, end = 0.0, -float("inf")
    for a, b in sorted(iv):
        if b > end:
            total += b - max(a, end)
            end = b
    return total


def cpu_seconds():
    """User + system CPU seconds of this process so far (every thread)."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def print_breakdown(b, indent="    "):
    """The lines of a `Timeline.report` (with "import", "wall", "cpu" added by the child)."""
    print(f"{indent}import gearjax {b['import']:.2f} s; the call {b['wall']:.2f} s wall, "
          f"{b['cpu']:.2f} s CPU (user + system, all threads; {b['cpu'] / b['wall']:.2f} cores)")
    for name, tr, lo, co, n, bg in b["programs"]:
        print(f"{indent}  {name:22s} trace {tr:5.2f} s, lower {lo:5.2f} s, compile {co:5.2f} s"
              + (f" ({n} programs)" if n > 1 else "") + (" (in a background thread)" if bg else ""))
    n, s = b["small"]
    print(f"{indent}  {n} small programs       {s:5.2f} s in all")
    print(f"{indent}  the calling thread in trace/lower/compile {b['main_busy']:.2f} s (any thread "
          f"{b['busy']:.2f} s); the rest of the call (run, host work) "
          f"{b['wall'] - b['busy']:.2f} s")
