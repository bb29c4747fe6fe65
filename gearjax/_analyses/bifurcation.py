"""Bifurcation diagrams (brute force) and run-up / run-down sweeps (continuation).

Results are ``xarray.Dataset`` objects with dimensions (parameter, ic, sample) — or
(direction, parameter, sample) for sweeps — saved and read back with `gj.save` / `gj.load`
(`gearjax/_io/files.py`).
"""

from __future__ import annotations

import json
import warnings
from typing import Any

import jax.numpy as jnp
import numpy as np

from .._core.engine import Solver
from .._systems.base import as_system, check_parameter, parameter_names, with_parameter  # noqa: F401
from .._systems.capabilities import plan_values, prewarm_after, sections_of_values
from .common import Progress as _Progress
from .common import check_values as _values
from .common import common_solver as _common_solver
from .common import contact_vars, initial_states, result_attrs
from .common import describe as _describe  # noqa: F401 (tracking, basins)
from .sections import classify

__all__ = ["bifurcation", "sweep"]

def _ics(ics, sys, rng_seed=0):
    """The initial states (B, d) of a diagram (16 random ones by default)."""
    return initial_states(ics, as_system(sys), default=16, rng_seed=rng_seed)


def bifurcation(system, param: str, values, *, ics=16, n_transient: int = 300, n_keep: int = 64,
                scale: str = "micro", lyapunov: bool | str = "aperiodic",
                solver: Solver | None = None,
                progress: bool = False, client=None):
    """Brute-force bifurcation diagram: section points against a parameter, from many
    initial conditions, each point labelled by `gj.classify`.

    **Arguments:**
    - ``system``: a `gj.Model` (nondimensional names) or a `gj.GearPair` (SI names); see
      `gj.parameter_names`. ``param``: the parameter; ``values``: its values.
    - ``ics``: a number of random initial states (default 16, around the static deflection)
      or an array (B, 2) of nondimensional states, used at every value.
    - ``n_transient``: meshes discarded; ``n_keep``: section points kept per state (meshes
      for ``scale="micro"``; combination cycles for ``"macro"``, at least 2 r meshes are
      analysed either way).
    - ``lyapunov``: as in `gj.classify` (``True`` computes λ_max for every point, for
      colouring by λ).
    - ``solver``: a `gj.Solver`; by default each value gets its own substeps per mesh
      (`gj.auto_substeps`), and values are grouped by substep count.
    - ``progress``: a progress bar with time remaining on stderr.
    - ``client``: a ``dask.distributed.Client``: the engine calls (chunks of values) run on
      the cluster's workers, with the same results (needs ``pip install gearjax[distributed]``
      here and on the workers; see docs/scaling.md).

    Many values go into one engine call (about ``BATCH_TRAJECTORIES`` = 2048 trajectories,
    values × states), spread over all devices when there are several.

    **Returns:** an ``xarray.Dataset`` with dims (param, ic, sample): section points ``x``,
    ``v``; per (param, ic): ``label``, ``micro_period``, ``macro_period``, ``n_clusters``,
    ``lyapunov``, contact fractions, ``impacts``, ``status``; per value ``r``. Interrupting
    (Ctrl-C) returns the values finished so far, with ``attrs["complete"] = 0``.
    """
    import xarray as xr

    check_parameter(system, param)
    vals = _values(values)
    if scale not in ("micro", "macro"):
        raise ValueError(f"scale must be 'micro' or 'macro', got {scale!r}")
    if lyapunov not in (True, False, "aperiodic"):
        raise ValueError(f"lyapunov must be True, False or 'aperiodic', got {lyapunov!r}")
    if client is not None:
        from .._core.distributed import check_client

        check_client(client)
    models = [with_parameter(system, param, v) for v in vals]
    ic = _ics(ics, as_system(models[0], _common_solver(models[:1], solver)))
    bar = _Progress(len(vals), f"bifurcation {param}", progress)
    rows, complete = _classified_many(models, ic, n_transient, n_keep, scale, lyapunov, solver, bar,
                                      client=client)
    if not complete:
        warnings.warn(f"bifurcation interrupted: returning the {len(rows)} finished values",
                      stacklevel=2)
        if not rows:
            raise KeyboardInterrupt
    return _dataset(xr, param, vals[: len(rows)], ic, rows, scale, n_transient, n_keep, system,
                    complete, kind="bifurcation")


#: trajectories per engine call when several values share one (values × initial conditions)
BATCH_TRAJECTORIES = 2048


def _value_solvers(models, solver):
    """The solver of each value, chosen for that value alone (for a gear model: its own
    substeps, `gj.auto_substeps`, so a wide range is not run at its smallest Ω's cost)."""
    return [_common_solver([m], solver) for m in models]


def _plan(models, ic, solver):
    """The engine calls of a multi-value run: values grouped by their solver (substeps),
    each group cut into chunks of about BATCH_TRAJECTORIES trajectories (values × states),
    all chunks of one size. Returns (prepared systems, [(indices of a chunk's values, padded
    chunk size)] in order of their first value, the largest substep count (None for the
    smoothed switch)): every chunk then runs in the same compiled program."""
    solvers = _value_solvers(models, solver)
    systems = [as_system(m, s) for m, s in zip(models, solvers)]
    per_call = max(1, BATCH_TRAJECTORIES // len(ic))
    groups, shared = plan_values(systems)
    # one chunk size for every group (the largest group's, balanced), so the groups share
    # one compiled shape; a smaller group's last chunk is padded
    longest = max(len(idx) for idx in groups)
    size = -(-longest // -(-longest // per_call))
    chunks = []
    for idx in groups:
        for c in range(-(-len(idx) // size)):
            chunks.append((idx[c * size:(c + 1) * size], size))
    chunks.sort(key=lambda ch: ch[0][0])
    return systems, chunks, shared


def _run_chunk(systems, size, shared, ic, n_transient, n_keep, scale, lyapunov):
    """One engine call for the values of one chunk (their prepared systems, padded to
    ``size`` by repeating the last so every chunk of a group has one compiled shape), then
    each value labelled from its own points by `classify_section`. Returns the rows. A pure
    function of its arguments: it runs the same wherever it runs (here or on a Dask worker)."""
    from .sections import Section, classify_section, poincare

    r = systems[0].r
    keep = max(n_keep, 2 * r) if scale == "micro" else max(n_keep * r, 2 * r)
    out = sections_of_values(systems, size, shared, ic, n_transient, keep)
    if out is None:  # no batched path: value by value
        secs = [poincare(s_j, jnp.asarray(ic), n_transient, keep, "micro") for s_j in systems]
    else:
        pts, st, contact, impacts = out
        secs = [Section(points=pts[j], scale="micro", r=r, first=int(n_transient),
                        status=st[j], contact=contact[j], impacts=impacts[j])
                for j in range(len(systems))]
    rows = []
    for sys_j, sec in zip(systems, secs):
        mo = classify_section(sys_j, sec, n_transient=n_transient, lyapunov=lyapunov)
        p = mo.points if scale == "micro" else mo.macro_points()
        rows.append((mo, np.asarray(p)[:, :n_keep], r))
    return rows


def _classified_many(models, ic, n_transient, n_keep, scale, lyapunov, solver, bar, client=None):
    """`_classified` for every model, several values per engine call (`_plan`,
    `_run_chunk`); with a Dask ``client`` the chunks run on the cluster's workers (the same
    chunks, so the same results). Returns (rows in value order, complete); on Ctrl-C the
    rows of the values finished before the first unfinished one."""
    systems, chunks, n_max = _plan(models, ic, solver)
    args = (ic, n_transient, n_keep, scale, lyapunov)
    after = prewarm_after(systems[0])
    if client is None and lyapunov is not False and len(models) > 8 and after is not None:
        # the λ / shooting checks of the labels run in one tangent program per solver:
        # compile the largest group's while the first sections compile and run
        from .stability import prewarm_tangents

        groups, _ = plan_values(systems)
        warm = prewarm_tangents(systems[max(groups, key=len)[0]], after=after)
    else:
        warm = None
    rows: dict[int, Any] = {}
    complete = True
    try:
        for sel, res in _map_chunks(client, [([systems[i] for i in sel], size, n_max)
                                             for sel, size in chunks], args,
                                    keys=[sel for sel, _ in chunks]):
            rows.update(zip(sel, res))
            bar.step(len(sel))
            if warm is not None:
                warm()  # (normally started while the first sections compiled)
    except KeyboardInterrupt:
        complete = False
    finally:
        if warm is not None:
            warm(cancel=True)  # never leave the listener behind (an error, Ctrl-C)
    out = []
    for i in range(len(models)):
        if i not in rows:
            break
        out.append(rows[i])
    return out, complete and len(out) == len(models)


def _map_chunks(client, items, args, keys):
    """Yield (key, `_run_chunk`(*item, *args)) for every chunk: here, one after another, or
    on a Dask cluster (``client``), as they finish. A worker that dies is replaced by Dask,
    which reruns its unfinished chunks elsewhere; finished ones are not lost."""
    if client is None:
        for key, item in zip(keys, items):
            yield key, _run_chunk(*item, *args)
        return
    from .._core.distributed import as_completed_chunks

    yield from as_completed_chunks(client, _run_chunk, items, args, keys)


def _classified(model, ys, n_transient, n_keep, scale, lyapunov, solver, start):
    """`classify` one value: (Motion, the section points kept (B, ≤ n_keep, 2), r)."""
    r = model.r
    keep = max(n_keep, 2 * r) if scale == "micro" else max(n_keep * r, 2 * r)
    mo = classify(model, ys, n_transient=n_transient, n_keep=keep, start=start, lyapunov=lyapunov,
                  solver=solver)
    pts = mo.points if scale == "micro" else mo.macro_points()
    return mo, np.asarray(pts)[:, :n_keep], r


def _dataset(xr, param, vals, ic, rows, scale, n_transient, n_keep, system, complete, kind,
             extra_dims=None):
    S = max(p.shape[-2] for _, p, _ in rows)
    d = rows[0][1].shape[-1]

    def pad(p):
        out = np.full(p.shape[:-2] + (S, d), np.nan)
        out[..., : p.shape[-2], :] = p
        return out

    pts = np.stack([pad(p) for _, p, _ in rows])  # (P, B, S, d)
    per = lambda f: np.stack([np.asarray(getattr(mo, f)) for mo, _, _ in rows])  # noqa: E731
    contact = per("contact")
    dims = (param, "ic")
    prep = as_system(system)
    sysd = prep.describe()
    if d == 2:  # the plane (x, v) of the gear model and of any 2-d system
        states: dict[str, Any] = {"x": ((param, "ic", "sample"), pts[..., 0]),
                                  "v": ((param, "ic", "sample"), pts[..., 1])}
        coords: dict[str, Any] = {"x0": ("ic", ic[:, 0]), "v0": ("ic", ic[:, 1])}
        units = "x, v nondimensional (x/b, dx/dτ / b); lyapunov per unit τ"
    else:  # d coordinates named by the system
        states = {"y": ((param, "ic", "sample", "state"), pts)}
        coords = {"state": list(sysd["state_names"]), "y0": (("ic", "state"), ic)}
        named = zip(sysd["state_names"], sysd["state_units"])
        units = (f"y: {', '.join(f'{n} [{u}]' for n, u in named)}; "
                 f"lyapunov per unit {sysd['time_unit']}")
    ds = xr.Dataset(
        {
            **states,
            "label": (dims, per("label").astype(str)),
            "micro_period": (dims, per("micro_period")),
            "macro_period": (dims, per("macro_period")),
            "n_clusters": (dims, per("n_clusters")),
            "cluster_spread": (dims, per("cluster_spread")),
            "lyapunov": (dims, per("lyapunov")),
            **contact_vars(prep, contact, dims),
            "impacts": (dims, per("impacts")),
            "status": (dims, per("status")),
            "r": ((param,), np.array([r for _, _, r in rows])),
        },
        coords={param: vals, "ic": np.arange(pts.shape[1]), "sample": np.arange(S), **coords},
        attrs=result_attrs(kind, system, complete=complete, prepared=prep, param=param, scale=scale,
                           n_transient=int(n_transient), n_keep=int(n_keep), units=units),
    )
    return ds


# ---------------------------------------------------------------------------------------
# Sweeps
# ---------------------------------------------------------------------------------------
def sweep(system, param: str, values, direction: str = "both", *, y0=None, n_transient: int = 300,
          n_keep: int = 64, scale: str = "micro", lyapunov: bool | str = False,
          amplitude_tol: float = 0.05, solver: Solver | None = None, progress: bool = False):
    """Run-up / run-down sweep: continuation in ``param``, each value starting from the
    state the previous value ended in (the first from ``y0``, default the static
    deflection + 1 at rest).

    ``direction``: ``"up"`` (values ascending), ``"down"`` (descending) or ``"both"``.
    Returns an ``xarray.Dataset`` with dims (direction, param, sample) — section points,
    labels, contact statistics, and the branch amplitude ``amplitude`` (peak-to-peak of x̄
    over the kept points) — and, for ``"both"``, ``attrs["hysteresis"]``: the intervals of
    the parameter where the up and down branches differ (label, or amplitude by more than
    ``amplitude_tol`` · max(amplitude, 1)), and ``attrs["jumps_up"]`` / ``["jumps_down"]``:
    the parameter values where a branch's amplitude jumps between neighbouring values by
    more than max(10 × its median step, a quarter of its range). Both attrs are JSON strings.
    """
    import xarray as xr

    check_parameter(system, param)
    vals = np.sort(_values(values))
    if direction not in ("up", "down", "both"):
        raise ValueError(f"direction must be 'up', 'down' or 'both', got {direction!r}")
    if scale not in ("micro", "macro"):
        raise ValueError(f"scale must be 'micro' or 'macro', got {scale!r}")
    models = [with_parameter(system, param, v) for v in vals]
    solver = _common_solver(models, solver)
    sys0 = as_system(models[0], solver)
    start = (np.asarray(sys0.default_state(), dtype=float) if y0 is None
             else np.asarray(sys0.check_state(y0, allow_batch=False)))
    dirs = ["up", "down"] if direction == "both" else [direction]
    bar = _Progress(len(vals) * len(dirs), f"sweep {param}", progress)
    out = {}
    complete = True
    try:
        for d in dirs:
            order = range(len(vals)) if d == "up" else range(len(vals) - 1, -1, -1)
            y = jnp.asarray(start)
            rows = {}
            k0 = 0
            for i in order:
                rows[i] = _classified(models[i], y[None], n_transient, n_keep, scale, lyapunov,
                                      solver, k0)
                mo = rows[i][0]
                last = np.asarray(mo.points)[0, -1]
                # carry the state on; keep the mesh phase so the excitation stays continuous
                k0 = mo.first + mo.points.shape[-2] - 1
                if np.all(np.isfinite(last)):
                    y = jnp.asarray(last)
                bar.step()
            out[d] = [rows[i] for i in range(len(vals)) if i in rows]
    except KeyboardInterrupt:
        complete = False
        warnings.warn("sweep interrupted: returning the finished values", stacklevel=2)
    if not out or any(len(v) != len(vals) for v in out.values()):
        done = {d: v for d, v in out.items() if len(v) == len(vals)}
        if not done:
            raise KeyboardInterrupt
        out, dirs = done, list(done)
    parts = [_dataset(xr, param, vals, start[None], out[d], scale, n_transient, n_keep, system,
                      complete, kind="sweep").isel(ic=0, drop=True) for d in dirs]
    ds = xr.concat(parts, dim="direction", combine_attrs="override")
    ds = ds.assign_coords(direction=dirs)
    x = ds["x"].values if "x" in ds else ds["y"].values[..., 0]
    amp = np.nanmax(x, axis=-1) - np.nanmin(x, axis=-1)
    ds["amplitude"] = (("direction", param), amp)
    for j, d in enumerate(dirs):
        ds.attrs[f"jumps_{d}"] = json.dumps(_jumps(vals, amp[j]))
    if len(dirs) == 2:
        ds.attrs["hysteresis"] = json.dumps(_hysteresis(vals, ds["label"].values, amp,
                                                        amplitude_tol))
    return ds


def _jumps(vals, amp):
    d = np.abs(np.diff(amp))
    if len(d) < 3 or not np.all(np.isfinite(d)):
        return []
    thr = max(10 * np.median(d), 0.25 * np.ptp(amp), 1e-9)
    return [float(0.5 * (vals[i] + vals[i + 1])) for i in np.nonzero(d > thr)[0]]


def _hysteresis(vals, labels, amp, tol):
    differ = ((labels[0] != labels[1])
              | (np.abs(amp[0] - amp[1]) > tol * np.maximum(np.maximum(amp[0], amp[1]), 1.0)))
    intervals, i = [], 0
    while i < len(vals):
        if differ[i]:
            j = i
            while j + 1 < len(vals) and differ[j + 1]:
                j += 1
            intervals.append([float(vals[i]), float(vals[j])])
            i = j + 1
        else:
            i += 1
    return intervals


