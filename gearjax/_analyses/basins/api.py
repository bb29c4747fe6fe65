"""`gj.basins` (a grid or a 2-d slice of the state space) and `gj.basin_fractions`: settings,
chunked runs that resume, and the result datasets.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
import warnings

import numpy as np

from ..._core import validate as _validate
from ..._core.engine import Solver
from ..._systems.base import as_system
from ..._systems.forced import auto_fixed_step
from ..common import ChunkStore, contact_vars, initial_states, result_attrs
from .catalogue import Catalogue
from .cellmap import _cell_map
from .grid import DIVERGED_FATE, UNRESOLVED_FATE, _Grid
from .metrics import basin_entropy, uncertainty_exponent
from .runner import Runner, _check_choice, _phases, check_section, resolve_settings
from .settings import RunnerSettings, settings_from


def _axis(name, spec):
    try:
        lo, hi, n = spec
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (lo, hi, n), got {spec!r}") from None
    for what, val in (("lo", lo), ("hi", hi)):
        if isinstance(val, bool) or not isinstance(val, (int, float, np.floating, np.integer)) \
                or not math.isfinite(float(val)):
            raise ValueError(f"{name}: {what} must be a finite number, got {val!r}")
    if not float(lo) < float(hi):
        raise ValueError(f"{name}: lo must be < hi, got lo = {lo!r}, hi = {hi!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"{name}: n must be an integer >= 2 grid points, got {n!r}")
    return float(lo), float(hi), int(n)




def _state_names(sys, plane=(0, 1)):
    """(coordinate names, units) of the basin grid's axes: ``x``, ``v`` (the first and
    second axis), with the long names and units of the state coordinates they span."""
    if sys.dim is None or sys.dim == 2:
        return ("x", "v"), tuple(sys.state_units[:2])
    names, units = sys.state_names, sys.state_units
    return (names[plane[0]], names[plane[1]]), (units[plane[0]], units[plane[1]])


#: the runner's knobs `basins` took as flat keywords before `gj.RunnerSettings` (still
#: read, with a DeprecationWarning)
_BASINS_LEGACY = ("start", "batch", "discover_meshes", "stop_after", "n_keep", "match_tol",
                  "chaos_steps", "lyapunov_meshes", "attractor_cell")
_FRACTIONS_LEGACY = ("start", "batch", "discover_meshes", "stop_after", "n_keep", "match_tol",
                     "cell", "chaos_steps", "lyapunov_meshes")


def basins(system, x=(-2.0, 4.0, 100), v=(-2.0, 2.0, 100), *, method: str = "brute",
           section: str = "macro", max_meshes: int = 3000, step_tol: float | None = 1e-9,
           settings: RunnerSettings | None = None, solver: Solver | None = None,
           margin: float = 0.5, entropy_box: int = 5, cell_steps: int | None = None,
           directory=None, chunk: int | None = None, progress: bool = False, client=None,
           plane=(0, 1), fixed=None, **legacy):
    """Basins of attraction on a grid of initial states (x̄, x̄') at the start of mesh ``start``
    — or on a 2-d slice of a d-dimensional state space.

    **Arguments:**
    - ``system``: a `gj.Model`, a `gj.GearPair` (its nondimensional model), a
      `gj.ForcedSystem` or any `gj.AbstractSystem`.
    - ``plane``: the two state coordinates the grid spans (indices, or the system's state
      names; default the first two); ``fixed``: a full state (d,) whose other coordinates
      the slice holds fixed (default 0; for a 2-d state there are none). A d-dimensional
      slice is mapped by brute force (cell mapping needs the whole state space on the
      grid).
    - ``x``, ``v``: (lo, hi, n) of the grid (nondimensional x̄ = x/b and x̄' for a gear
      model; y[0], y[1] for a ForcedSystem). Grid point (i, j) is the state at the start of
      mesh ``start`` (default 0): for r > 1 the basin depends on the phase of the
      combination cycle, which is part of the question (MODEL.md §6).
    - ``method``: ``"brute"`` (every grid point integrated, with early stopping) or
      ``"cell"`` (cell mapping, boundary cells redone by brute force).
    - ``section``: ``"macro"`` (default; the map of r meshes, whose steady motions are
      fixed sets) or ``"micro"`` (one mesh per step; for r > 1 the fate grid holds one copy
      per mesh phase). Both are the same when r = 1.
    - ``max_meshes``: a trajectory with no verdict after this many meshes is labelled
      unresolved (−2) (default 3000).
    - ``settings``: a `gj.RunnerSettings`, the runner's other knobs (``start``, ``batch``,
      ``discover_meshes``, ``stop_after``, ``n_keep``, ``match_tol``, ``chaos_steps``,
      ``lyapunov_meshes``, ``attractor_cell``; its ``cell`` is not used here: the fate
      grid is the basin grid's). ``section``, ``max_meshes`` and ``step_tol`` are fields
      of it and keywords here too (at its default, a keyword leaves the settings' value);
      the other knobs given as flat keywords still work, with a DeprecationWarning. Grid
      point (i, j) is the state at the start of mesh ``settings.start``.
    - ``margin``: the fate grid extends the basin grid by this fraction of its size on
      every side (states outside it are never looked up, only integrated).
    - ``cell_steps``: section steps per cell-mapping step (default: at least 8 meshes), so
      that the map contracts more than a cell across a step.
    - ``directory``: write each chunk of ``chunk`` grid points there as it finishes and
      resume from it (a directory written with other settings is refused). The first chunk
      runs alone; the others start from its state and are independent of each other.
    - ``client``: a ``dask.distributed.Client`` (brute force only): the chunks after the
      first run on the cluster's workers, with the same results as here (see
      docs/scaling.md).
    - ``step_tol``: for a smooth `gj.ForcedSystem` without ``steps_per_period``, the
      accuracy target of the automatic fixed step: the smallest count of fixed Dopri8
      steps per period (8, 16, … 2048) whose period map agrees with twice as many steps to
      ``step_tol`` · max(1, |y|) on a sample of the grid states and their images, checked
      against the adaptive solver; where none does, or the field has switches, the
      adaptive solver is kept. The choice is in the attrs (``integrator``). None: the
      system's own solver.

    **Returns:** an ``xarray.Dataset``: ``basin`` (v, x), the attractor index of each grid
    point (−1 diverged, −2 unresolved); ``steps`` (v, x), section steps integrated; per
    attractor ``label`` (as `gj.classify` names it), ``fraction``, ``fraction_error``
    (binomial standard error over the grid points), ``micro_period``, ``macro_period``,
    ``n_clusters``, ``lyapunov``, ``contact_*``, ``impacts`` and the representative
    section points ``points_x``, ``points_v`` on Σ_M (NaN-padded); attrs with the settings
    (``runner_settings``: the `gj.RunnerSettings` it ran with, as JSON), the system, the
    basin entropy, the uncertainty exponent, the shared cells and, for cell mapping, the
    boundary and sink fractions.
    """
    rs = settings_from(settings, legacy, "basins", _BASINS_LEGACY, section=section,
                       max_meshes=max_meshes, step_tol=step_tol)
    section = rs.section
    _check_choice("method", method, ("brute", "cell"))
    x = _axis("x", x)
    v = _axis("v", v)
    sys = as_system(system, solver)
    d = 2 if sys.dim is None else int(sys.dim)
    plane, base = _slice(sys, d, plane, fixed)
    _check_basins(sys, d, method, section, margin, client)
    xs = np.linspace(*x)
    vs = np.linspace(*v)
    N = len(xs) * len(vs)
    cfg = resolve_settings(rs, sys, N)
    grid = _fate_grid(sys, cfg, xs, vs, margin) if d == 2 else \
        _slice_fate_grid(sys, cfg, xs, vs, margin, plane, base)
    step = sys.section_step(section)
    if cell_steps is None:
        cell_steps = max(1, -(-8 // step))
    cell_steps = _validate.count("cell_steps", cell_steps, 1)
    X, V = np.meshgrid(xs, vs)
    ics = np.repeat(base[None], X.size, axis=0)
    ics[:, plane[0]], ics[:, plane[1]] = X.ravel(), V.ravel()
    sys, integrator = auto_fixed_step(sys, ics, rs.step_tol)
    shape = (len(vs), len(xs))
    record = {"method": method, "section": section, "x": list(x), "v": list(v),
              **({"plane": list(plane), "fixed": base.tolist()} if d > 2 else {}),
              "settings": dataclasses.asdict(cfg), "margin": margin, "cell_steps": cell_steps,
              "system": _describe(system)}
    t0 = time.perf_counter()
    extra = {}
    from ..common import Progress as _Progress

    bar = _Progress(N, f"basins ({method})", progress)
    complete = True
    if method == "brute":
        fate, used, cat, shared, complete = _chunked(sys, grid, cfg, ics, directory, chunk,
                                                     record, bar, shape, client=client)
    else:
        fate, used, cat, shared, extra = _by_cell_mapping(sys, grid, cfg, ics, xs, vs, shape,
                                                          cell_steps)
        bar.step(N)
    wall = time.perf_counter() - t0
    import xarray as xr  # imported while the device program compiled (runner._prepare_results)

    ds = _dataset(xr, sys, xs, vs, fate.reshape(len(vs), len(xs)), used.reshape(len(vs), len(xs)),
                  cat, record, shared, entropy_box, complete, plane=plane, d=d)
    ds.attrs.update(extra)
    ds.attrs.update(_device_attrs())
    ds.attrs["runner_settings"] = rs.to_json()
    if integrator:
        ds.attrs["integrator"] = integrator
    ds.attrs["wall_time_s"] = wall
    return ds


def _check_basins(sys, d, method, section, margin, client):
    if d > 2 and method == "cell":
        raise ValueError(f"method='cell' maps the whole state space on the grid, which needs a "
                         f"2-d state; the system's state has {d} dimensions (allowed for a "
                         "slice: method='brute')")
    check_section(sys, section, method)
    if not (isinstance(margin, (int, float)) and 0 <= margin <= 4):
        raise ValueError(f"margin must be a number in [0, 4], got {margin!r}")
    if client is not None:
        if method != "brute":
            raise ValueError(f"client runs the brute force's chunks; got method={method!r} "
                             "(allowed with a client: 'brute')")
        from ..._core.distributed import check_client

        check_client(client)


def _by_cell_mapping(sys, grid, cfg, ics, xs, vs, shape, cell_steps):
    """Cell mapping of the grid, its boundary cells redone by brute force: (fates, steps,
    catalogue, shared cells, the attrs of the method)."""
    N = len(ics)
    gfate = np.full(N, UNRESOLVED_FATE)
    runner = Runner(sys, grid, cfg, topo=(shape, gfate, grid.index(ics)))
    cgrid_fate, boundary, sink, n_groups = _cell_map(runner, xs, vs, cell_steps)
    fate = cgrid_fate.ravel().copy()
    used = np.full(N, cell_steps)
    redo = np.nonzero(boundary.ravel())[0]
    keep = np.nonzero(~boundary.ravel() & (fate >= 0))[0]
    # the mapped cells are known basin cells for the brute-force redo
    gfate[keep] = fate[keep]
    runner.claim_interior(keep)
    if len(redo):
        f2, u2 = runner.run(ics[redo], gidx=redo)
        fate[redo] = f2
        used[redo] = u2 + cell_steps
    extra = {"boundary_fraction": float(boundary.mean()), "sink_fraction": float(sink.mean()),
             "cell_groups": int(n_groups), "corner_samples": runner.corner_samples}
    return fate, used, runner.cat, runner.shared, extra


def _fate_grid(sys, cfg, xs, vs, margin):
    dx, dv = xs[1] - xs[0], vs[1] - vs[0]
    mx = int(round(margin * len(xs)))
    mv = int(round(margin * len(vs)))
    P = _phases(sys, cfg.section)
    g = _Grid.plane(xs[0] - mx * dx, vs[0] - mv * dv, dx, dv, len(xs) + 2 * mx, len(vs) + 2 * mv, P)
    if P * g.size > 60_000_000:
        raise ValueError(f"the fate grid would hold {P} phases × {g.size} cells = {P * g.size:.3g} "
                         "cells (section='micro' keeps one copy per mesh phase of r = "
                         f"{sys.r}); allowed: at most 6e7 — use section='macro', a coarser grid or "
                         "a smaller margin")
    return g


def _slice(sys, d, plane, fixed):
    """The grid's two coordinates (indices) and the state that fixes the others."""
    names = list(sys.state_names) if sys.dim is not None else []
    try:
        idx = [names.index(p) if isinstance(p, str) else int(p) for p in plane]
    except (TypeError, ValueError):
        raise ValueError(f"plane must be two state coordinates (indices < {d} or names in "
                         f"{names}), got {plane!r}") from None
    if len(idx) != 2 or idx[0] == idx[1] or not all(0 <= i < d for i in idx):
        raise ValueError(f"plane must be two different state coordinates (indices < {d} or "
                         f"names in {names}), got {plane!r}")
    if fixed is None:
        base = np.zeros(d)
    else:
        base = np.asarray(sys.check_state(fixed, allow_batch=False), dtype=float).copy()
        if base.shape != (d,):
            raise ValueError(f"fixed must be a state of shape ({d},), got {base.shape}")
    return tuple(idx), base


def _slice_fate_grid(sys, cfg, xs, vs, margin, plane, base):
    """The fate grid of a 2-d slice of a d-dimensional state space: the basin grid's cells
    (with ``margin``) along the two plane coordinates; along each other coordinate cells of
    the smaller grid step, centred on the fixed value, over the plane's larger extent. Its
    codes are held sparsely (only claimed cells)."""
    dx, dv = xs[1] - xs[0], vs[1] - vs[0]
    mx, mv = int(round(margin * len(xs))), int(round(margin * len(vs)))
    lo, h, n = [0.0] * len(base), [0.0] * len(base), [0] * len(base)
    lo[plane[0]], h[plane[0]], n[plane[0]] = xs[0] - mx * dx, dx, len(xs) + 2 * mx
    lo[plane[1]], h[plane[1]], n[plane[1]] = vs[0] - mv * dv, dv, len(vs) + 2 * mv
    cell = min(dx, dv)
    span = max(n[plane[0]] * dx, n[plane[1]] * dv)
    for k in range(len(base)):
        if k not in plane:
            m = int(math.ceil(span / cell)) | 1  # odd: one cell centred on the fixed value
            lo[k], h[k], n[k] = base[k] - (m // 2) * cell, cell, m
    return _Grid(tuple(float(a) for a in lo), tuple(float(a) for a in h), tuple(n),
                 _phases(sys, cfg.section))


def _describe(system):
    from ..common import describe

    try:
        return describe(system)
    except Exception:  # noqa: BLE001  (a description must never stop a run)
        return json.dumps({"type": type(system).__name__})


def _chunked(sys, grid, cfg, ics, directory, chunk, settings, bar, shape, client=None):
    """Brute force over the grid in chunks; with a directory each chunk is written as it
    finishes, and finished chunks are read back instead of recomputed.

    Chunks run in two waves: the first chunk alone (it finds the attractors and claims
    their basin cells), then every other chunk from the state after the first — so they are
    independent of each other and can run anywhere (on the workers of a Dask ``client``, or
    here one after another) with the same results. Their catalogues are then merged in
    chunk order (a new attractor matching an earlier one is the same attractor)."""
    N = len(ics)
    chunk = N if chunk is None and directory is None else (chunk or 16384)
    chunk = _validate.count("chunk", chunk, 1)
    # a spread-out order: neighbouring grid points land in different parts of the stream,
    # so basin cells fill in evenly
    order = np.random.default_rng(12345).permutation(N)
    pieces = [order[a:a + chunk] for a in range(0, N, chunk)]
    store = None if directory is None else ChunkStore(
        directory, json.dumps({k: settings[k] for k in settings if k != "system"}, sort_keys=True)
        + hashlib.sha256(settings["system"].encode()).hexdigest())
    results, complete = _run_chunks(sys, grid, cfg, ics, shape, pieces, store, bar, client)
    return _merge_chunks(sys, grid, cfg, ics, shape, pieces, results, complete)


def _read_chunk(p):
    with np.load(p, allow_pickle=False) as z:
        return z["fate"], z["used"], str(z["catalogue"])


def _run_chunks(sys, grid, cfg, ics, shape, pieces, store, bar, client):
    """The chunks' results {chunk: (fates, steps, catalogue JSON)}, in two waves (the first
    alone, then the rest from its state), finished ones read back; (results, complete)."""
    def saved(c):
        return None if store is None else store.read(c, _read_chunk)

    def write(c, res):
        if store is not None:
            store.write(c, lambda tmp: np.savez(tmp, fate=res[0], used=res[1],
                                                catalogue=np.asarray(res[2])))

    fate = np.full(len(ics), UNRESOLVED_FATE)
    complete = True
    results = {}
    try:
        res0 = saved(0)
        if res0 is None:
            res0 = _basin_chunk(sys, grid, cfg, Catalogue().to_json(), fate, ics, shape, pieces[0],
                                bar)
            write(0, res0)
        else:
            bar.step(len(pieces[0]))
        results[0] = res0
        fate0 = fate.copy()
        fate0[pieces[0]] = res0[0]
        todo = []
        for c in range(1, len(pieces)):
            res = saved(c)
            if res is None:
                todo.append(c)
            else:
                results[c] = res
                bar.step(len(pieces[c]))
        items = [(sys, grid, cfg, res0[2], fate0, ics, shape, pieces[c]) for c in todo]
        if client is None:
            gen = ((c, _basin_chunk(*item, bar)) for c, item in zip(todo, items))
        else:
            from ..._core.distributed import as_completed_chunks

            gen = as_completed_chunks(client, _basin_chunk, items, (), keys=todo)
        for c, res in gen:
            write(c, res)
            results[c] = res
            if client is not None:
                bar.step(len(pieces[c]))
    except KeyboardInterrupt:
        complete = False
        warnings.warn("basins interrupted: the finished chunks are kept; unfinished points are "
                      "labelled −2", stacklevel=4)
    return results, complete


def _merge_chunks(sys, grid, cfg, ics, shape, pieces, results, complete):
    """Fates, steps and one catalogue from the chunks' results, merged in chunk order (a
    new attractor of a later chunk matching an earlier one is the same attractor)."""
    fate = np.full(len(ics), UNRESOLVED_FATE)
    used = np.zeros(len(ics), int)
    # merge in chunk order: the first chunk's catalogue, then each chunk's new attractors
    cat = Catalogue.from_json(results[0][2]) if 0 in results else Catalogue()
    n0 = len(cat)
    for c in sorted(results):
        f, u, cj = results[c]
        mapping = np.arange(max(n0, 1))
        if c:
            items_c = Catalogue.from_json(cj).items
            mapping = np.zeros(len(items_c), int)
            for a, e in enumerate(items_c):
                if a < n0:
                    mapping[a] = a
                    continue
                j = cat.match(e, grid, cfg.match_tol)
                if j < 0:
                    cat.items.append(e)
                    j = len(cat) - 1
                mapping[a] = j
        f = np.asarray(f)
        fate[pieces[c]] = np.where(f >= 0, mapping[np.clip(f, 0, len(mapping) - 1)], f)
        used[pieces[c]] = u
    # the shared cells of the final state (the same whichever chunks were resumed)
    shared = _restored(sys, grid, cfg, cat, fate, ics, shape).shared
    return fate, used, cat, shared, complete


def _basin_chunk(sys, grid, cfg, cat_json, fate, ics, shape, idx, bar=None):
    """One chunk of the brute force: the runner restored from (catalogue, finished fates),
    run on the grid points ``idx``. Returns (fates, meshes used, catalogue JSON). A pure
    function of its arguments: the same here or on a Dask worker."""
    runner = _restored(sys, grid, cfg, Catalogue.from_json(cat_json), fate, ics, shape)
    f, u = runner.run(ics[idx], progress=bar, gidx=idx)
    return np.asarray(f), np.asarray(u), runner.cat.to_json()


def _restored(sys, grid, cfg, cat, fate, ics, shape):
    """A runner in the state rebuilt from saved data alone: the catalogue's cells and the
    interior grid points among the finished ones."""
    runner = Runner(sys, grid, cfg, Catalogue.from_json(cat.to_json()),
                    topo=(shape, fate.copy(), grid.index(ics)))
    runner.claim_interior(np.nonzero(fate >= 0)[0])
    return runner


def _dataset(xr, sys, xs, vs, basin, used, cat, settings, shared, entropy_box, complete,
             plane=(0, 1), d=2):
    A = len(cat)
    N = basin.size
    names, units = _state_names(sys, plane)
    pts = cat.points(d)
    px, pv = pts[..., plane[0]], pts[..., plane[1]]
    npts = px.shape[1]
    counts = np.array([np.sum(basin == a) for a in range(A)], float)
    frac = counts / N
    err = np.sqrt(frac * (1 - frac) / N)
    get = lambda k, dt=float: np.array([e[k] for e in cat.items], dtype=dt)  # noqa: E731
    # (no attractor found: an empty (0, 0) block, which contact_vars widens to the columns)
    contact = np.array([e["contact"] for e in cat.items], float).reshape(A, -1 if A else 0)
    ds = xr.Dataset(
        {
            "basin": (("v", "x"), basin.astype(np.int32)),
            "steps": (("v", "x"), used.astype(np.int32)),
            "label": (("attractor",), np.array([e["label"] for e in cat.items], dtype=str)),
            "fraction": (("attractor",), frac),
            "fraction_error": (("attractor",), err),
            "micro_period": (("attractor",), get("micro_period", int)),
            "macro_period": (("attractor",), get("macro_period", int)),
            "n_clusters": (("attractor",), get("n_clusters", int)),
            "lyapunov": (("attractor",), get("lyapunov")),
            **contact_vars(sys, contact, ("attractor",)),
            "impacts": (("attractor",), get("impacts")),
            "points_x": (("attractor", "point"), px),
            "points_v": (("attractor", "point"), pv),
            **({"points": (("attractor", "point", "state"), pts)} if d > 2 else {}),
        },
        coords={"x": ("x", xs, {"long_name": names[0], "units": units[0],
                                "label": f"{sys.state_labels[plane[0]]} at the start of "
                                         f"{sys.step_name} {settings['settings']['start']}"}),
                "v": ("v", vs, {"long_name": names[1], "units": units[1],
                                "label": sys.state_labels[plane[1]]}),
                "attractor": np.arange(A), "point": np.arange(npts),
                **({"state": list(sys.state_names)} if d > 2 else {})},
    )
    if d > 2:
        ds.attrs.update(plane=json.dumps(list(plane)), fixed=json.dumps(settings["fixed"]))
    ent = basin_entropy(basin, entropy_box) if min(basin.shape) >= entropy_box else {}
    unc = uncertainty_exponent(basin) if min(basin.shape) >= 8 else {}
    ds.attrs.update(result_attrs("basins", settings["system"], complete=complete, prepared=sys))
    ds.attrs.update({
        "method": settings["method"], "section": settings["section"],
        "start": int(settings["settings"]["start"]), "r": int(sys.r),
        "grid_note": "grid points are the states at the start of mesh "
                     f"{settings['settings']['start']}",
        "settings": json.dumps(settings["settings"]),
        "diverged_fraction": float(np.mean(basin == DIVERGED_FATE)),
        "unresolved_fraction": float(np.mean(basin == UNRESOLVED_FATE)),
        "shared_cells": int(shared),
        "basin_entropy": ent.get("S_b", float("nan")),
        "boundary_basin_entropy": ent.get("S_bb", float("nan")),
        "fractal_boundary": int(ent.get("fractal", False)),
        "entropy_box": int(entropy_box),
        "uncertainty_exponent": unc.get("alpha", float("nan")),
        "uncertainty_exponent_error": unc.get("alpha_error", float("nan")),
        "catalogue": cat.to_json(),
    })
    return ds


def _device_attrs(runner=None):
    """What the device program did (its calls and steps, where one runner did all), the
    queue's split."""
    from .runner import QUEUE_CHUNK

    calls = {} if runner is None else {"device_calls": int(runner.calls),
                                       "device_steps": int(runner.steps)}
    return {**calls, "queue_chunk": int(QUEUE_CHUNK),
            "queue_note": f"initial states held on the device {QUEUE_CHUNK} at a time (a longer "
                          "queue is split; the working set carries over)"}


def point_vars(dims, pts):
    """Attractor points (…, point, d) as dataset variables: ``points_x``/``points_v`` for a
    2-d state (the plane of the gear model), ``points`` (…, point, state) otherwise."""
    if pts.shape[-1] == 2:
        return {"points_x": (dims + ("point",), pts[..., 0]),
                "points_v": (dims + ("point",), pts[..., 1])}
    return {"points": (dims + ("point", "state"), pts)}


def ic_coords(arr):
    """Initial states (B, d) as dataset coordinates over ``ic``: ``x0``/``v0`` for a 2-d
    state, ``y0`` (ic, state) otherwise."""
    if arr.shape[1] == 2:
        return {"x0": ("ic", arr[:, 0]), "v0": ("ic", arr[:, 1])}
    return {"y0": (("ic", "state"), arr)}


def _fates(sys, arr, cfg, cell):
    """The early-stopping brute force on states ``arr`` (B, d) with a fate grid of
    ``cell``-sized cells over their bounding box, doubled (`box_grid`): (runner, fates,
    steps used)."""
    runner = Runner(sys, box_grid(sys, cfg, cell, arr), cfg)
    fate, used = runner.run(arr)
    return runner, fate, used


def box_grid(sys, cfg, cell, box):
    """The fate grid of a run of `Runner` from the states ``box`` (B, d): ``cell``-sized
    cells over their bounding box, doubled."""
    lo, hi = box.min(0), box.max(0)
    span = np.maximum(hi - lo, 10 * cell)
    lo, hi = lo - span / 2, hi + span / 2
    n = np.ceil((hi - lo) / cell).astype(int) + 1
    return _Grid(tuple(float(a) for a in lo), (float(cell),) * len(lo), tuple(int(k) for k in n),
                 _phases(sys, cfg.section))


def basin_fractions(system, ics, *, section: str = "macro", max_meshes: int = 3000,
                    step_tol: float | None = 1e-9, settings: RunnerSettings | None = None,
                    solver: Solver | None = None, **legacy):
    """Monte Carlo basin fractions from arbitrary initial states ``ics`` (B, d) at the start
    of mesh ``settings.start``, by the same early-stopping brute force as `basins` (fate
    grid of ``settings.cell``-sized cells over the states' bounding box, doubled).
    ``settings``: a `gj.RunnerSettings` (``section``, ``max_meshes`` and ``step_tol`` also
    keywords here, as in `basins`; the other knobs as flat keywords still work, with a
    DeprecationWarning); ``step_tol``: the automatic fixed step of a smooth
    `gj.ForcedSystem`, as in `basins`.

    **Returns:** an ``xarray.Dataset``: ``fate`` (ic) (attractor index, −1 diverged, −2
    unresolved), per attractor ``label``, ``fraction`` and ``fraction_error`` (the
    binomial standard error sqrt(f (1 − f) / B)), periods, λ_max and section points; attrs
    ``diverged_fraction`` and ``unresolved_fraction`` with their errors, and
    ``runner_settings`` (the `gj.RunnerSettings` it ran with, as JSON).
    """
    rs = settings_from(settings, legacy, "basin_fractions", _FRACTIONS_LEGACY,
                       section=section, max_meshes=max_meshes, step_tol=step_tol)
    sys = as_system(system, solver)
    arr = initial_states(ics, sys, finite=True)
    d = arr.shape[1]
    sys, integrator = auto_fixed_step(sys, arr, rs.step_tol)
    check_section(sys, rs.section, "brute")
    cfg = resolve_settings(rs, sys, len(arr))
    runner, fate, used = _fates(sys, arr, cfg, rs.cell)
    cat = runner.cat
    A, B = len(cat), len(arr)
    frac = np.array([np.mean(fate == a) for a in range(A)])
    err = np.sqrt(frac * (1 - frac) / B)
    pts = cat.points(d)
    npts = pts.shape[1]
    fd = float(np.mean(fate == DIVERGED_FATE))
    fu = float(np.mean(fate == UNRESOLVED_FATE))
    import xarray as xr  # imported while the device program compiled (runner._prepare_results)

    ds = xr.Dataset(
        {"fate": (("ic",), fate.astype(np.int32)), "steps": (("ic",), used.astype(np.int32)),
         "label": (("attractor",), np.array([e["label"] for e in cat.items], dtype=str)),
         "fraction": (("attractor",), frac), "fraction_error": (("attractor",), err),
         "micro_period": (("attractor",), np.array([e["micro_period"] for e in cat.items], int)),
         "macro_period": (("attractor",), np.array([e["macro_period"] for e in cat.items], int)),
         "lyapunov": (("attractor",), np.array([e["lyapunov"] for e in cat.items], float)),
         **point_vars(("attractor",), pts)},
        coords={**ic_coords(arr), "attractor": np.arange(A), "point": np.arange(npts)},
        attrs={**result_attrs("basin_fractions", system, prepared=sys),
               "section": rs.section, "start": int(rs.start), "r": int(sys.r),
               "runner_settings": rs.to_json(),
               "diverged_fraction": fd, "diverged_fraction_error": math.sqrt(fd * (1 - fd) / B),
               "unresolved_fraction": fu, "shared_cells": int(runner.shared),
               "settings": json.dumps(dataclasses.asdict(cfg)), "catalogue": cat.to_json(),
               **_device_attrs(runner),
               **({"integrator": integrator} if integrator else {})})
    return ds
