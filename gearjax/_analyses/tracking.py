"""Attractors tracked across a parameter: births, deaths, coexistence and basin fractions
(MODEL.md §6).

At every value of the parameter the attractors are found by the basins' early-stopping
brute force (`gj.basin_fractions`: the same catalogue, classification and matching) from a
fixed set of initial states, **plus seeds**: a few section points of every attractor alive
at the previous value. Seeds find an attractor again when its basin has become too small
for the fixed states to hit (they never count towards the basin fractions), and they carry
the identities: **identity by continuation**. An attractor at the new value is the same as
the previous attractor whose seeds landed on it (the fate of each seed, from the same
runner), however far it has moved; one to one, the largest share of an attractor's seeds
first. Distance (the Hausdorff distance between Σ_M point sets, for N-n motions all
clusters together, relative to their extent) decides only between candidates: two previous
attractors whose seeds all landed on one new attractor are a **merger** — the nearer goes
on, the other dies there (equally near: the larger basin goes on), its death recorded with
``merged_into``; and a previous attractor none of whose seeds landed anywhere (seeds=0,
or all diverged) is matched to a new one no identity went to by distance alone, closest
pairs first, up to ``match_distance``. A continued attractor keeps its identity (its label
may change, as at a supercritical period doubling), a previous attractor left without a
continuation has died, a new one without an identity is born. This is the "seed,
continue, match" scheme of Attractors.jl's global continuation.
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np

from .._core.engine import pow2ceil
from .._systems.base import as_system, with_parameter
from .._systems.capabilities import swing
from .basins import (
    DIVERGED_FATE,
    UNRESOLVED_FATE,
    Catalogue,
    Runner,
    _fates,
    _hausdorff,
    box_grid,
    check_section,
    ic_coords,
    point_vars,
    resolve_settings,
)
from .basins.settings import RunnerSettings, settings_from
from .common import Progress as _Progress
from .common import check_step_tol, initial_states, result_attrs
from .common import check_values as _values
from .common import common_solver as _common_solver

__all__ = ["track_attractors"]


def _grid_states(grid):
    from .basins import _axis

    if not isinstance(grid, (tuple, list)) or len(grid) != 2:
        raise ValueError(f"grid must be ((x_lo, x_hi, nx), (v_lo, v_hi, nv)), got {grid!r}")
    xlo, xhi, nx = _axis("grid x", grid[0])
    vlo, vhi, nv = _axis("grid v", grid[1])
    X, V = np.meshgrid(np.linspace(xlo, xhi, nx), np.linspace(vlo, vhi, nv))
    return np.stack([X.ravel(), V.ravel()], 1)


def fixed_step_of_values(systems, arr, step_tol):
    """The automatic fixed step (`auto_fixed_step`) for the systems of every value: chosen
    at the first and the last value, the larger step count for all. (systems, note)."""
    from .._systems.forced import auto_fixed_step, with_steps

    check_step_tol(step_tol)
    first, note = auto_fixed_step(systems[0], arr, step_tol)
    if first is systems[0]:
        return systems, note
    last, note_l = auto_fixed_step(systems[-1], arr, step_tol)
    if last is systems[-1]:  # the target not met at the last value: adaptive for all
        return systems, note_l
    N = max(first.steps_per_period, last.steps_per_period)
    return [with_steps(s, N) for s in systems], (note if N == first.steps_per_period else note_l)


def tracking_states(sys0, ics, grid, rng_seed):
    """The fixed initial states of a tracking run: the points of ``grid``, or ``ics`` (256
    random states of the system's default box when None); not both (a ValueError)."""
    if grid is not None and ics is not None:
        raise ValueError("give ics or grid, not both")
    if grid is not None:
        return _grid_states(grid)
    return initial_states(ics, sys0, default=256, rng_seed=rng_seed, finite=True)


def _distance(a, b):
    """The Hausdorff distance between point sets a and b, relative to max(1, their extent)
    (the largest coordinate range of the two together): a large attractor may move further
    between two values than a small one and still be the same."""
    both = np.concatenate([a, b])
    return _hausdorff(a, b) / max(1.0, float(np.max(np.ptp(both, axis=0))))


def match_attractors(prev, items, limit):
    """One-to-one matching of the previous value's attractors ``prev`` {gid: macro points}
    to this value's catalogue ``items``, closest pairs first, distance <= limit:
    {local index: gid}."""
    pairs = []
    for a, e in enumerate(items):
        for g, pts in prev.items():
            d = _distance(np.atleast_2d(np.asarray(e["macro"])), pts)
            if d <= limit:
                pairs.append((d, a, g))
    out, used = {}, set()
    for d, a, g in sorted(pairs):
        if a not in out and g not in used:
            out[a] = g
            used.add(g)
    return out


def _continue(prev, fraction, items, owners, fates, limit):
    """Identities by continuation: ({local index: gid}, {merged gid: the gid it merged
    into}). ``prev`` {gid: macro points} are the previous value's attractors, ``fraction``
    their basin fractions, ``items`` this value's catalogue; seed j of attractor
    ``owners[j]`` ended with ``fates[j]`` (a catalogue index, < 0 for none).

    An attractor here is the continuation of the previous attractor whose seeds landed on
    it. One to one, the pairs (previous g, new a) with the largest share of g's seeds
    first; between equal shares (two previous attractors whose seeds all landed on one
    new attractor) the nearer (the distance of `_distance`), then the larger basin. A
    previous attractor whose seeds landed only on attractors continued by others has merged
    into the one most of its seeds (then the nearer) reached; it dies there. The distance
    decides alone, up to ``limit`` (as `match_attractors`), between the previous attractors none of
    whose seeds landed (diverged, unresolved, or no seeds) and the new attractors left
    without an identity."""
    owners, fates = np.asarray(owners, int), np.asarray(fates, int)
    pts = [np.atleast_2d(np.asarray(e["macro"], float)) for e in items]
    share = {}
    for g in prev:
        f = fates[owners == g]
        for a in np.unique(f[f >= 0]):
            share[(g, int(a))] = float(np.mean(f == a))

    def rank(ga):
        g, a = ga
        return -share[ga], _distance(pts[a], prev[g]), -fraction.get(g, 0.0), g, a

    ids, used = {}, set()
    for g, a in sorted(share, key=rank):
        if a not in ids and g not in used:
            ids[a] = g
            used.add(g)
    merged = {}
    for g, a in sorted(share, key=rank):
        if g not in used and g not in merged:
            merged[g] = ids[a]  # every a it reached is taken (else it would have one)
    landed = {g for g, _ in share}
    rest = [a for a in range(len(items)) if a not in ids]
    by_distance = match_attractors({g: p for g, p in prev.items() if g not in landed},
                                   [items[a] for a in rest], limit)
    ids.update({rest[k]: g for k, g in by_distance.items()})
    return ids, merged


def _swings(sys, items, start, amplitude_meshes):
    """DTE amplitude (half peak-to-peak of x̄, 64 samples per mesh) of each catalogue entry
    over a window that covers at least one period (periodic entries) or ``amplitude_meshes``
    meshes."""
    out = np.full(len(items), np.nan)
    groups: dict[int, list] = {}
    for a, e in enumerate(items):
        # a window of at least one period covers the whole periodic orbit; at least
        # amplitude_meshes and powers of two keep the compiled shapes few
        p = int(e["micro_period"]) if e["periodic"] else 0
        W = max(int(amplitude_meshes), p, sys.r)
        groups.setdefault(pow2ceil(W), []).append(a)
    for W, idx in groups.items():
        y = np.stack([np.atleast_2d(np.asarray(items[a]["macro"]))[0] for a in idx])
        B = 8 * max(1, -(-len(idx) // 8))
        pad = np.zeros((B, y.shape[1]))
        pad[: len(idx)] = y
        amp = np.asarray(swing(sys, pad, start, W, spm=64))[: len(idx)]
        out[idx] = amp
    return out


def value_fates(sys, arr, cfg, cell):
    """The first wave at one value: the early-stopping brute force from the fixed states
    alone. Returns (fates (B,), catalogue JSON). A pure function of its arguments, the same
    here or on a Dask worker, and independent of every other value."""
    runner, fate, _ = _fates(sys, arr, cfg, cell)
    return np.asarray(fate), runner.cat.to_json()


def seeded_fates(sys, arr, cfg, cell, cat_json, seed_pts):
    """The second wave at one value: the catalogue of the first wave, and the attractors
    that seeds (points of the previous value's attractors) reach beyond it, on the same
    fate grid. Returns (the catalogue's items, the fate of each seed: its catalogue
    index, −1 diverged, −2 unresolved)."""
    cat = Catalogue.from_json(cat_json)
    if not len(seed_pts):
        return cat.items, np.zeros(0, int)
    runner = Runner(sys, box_grid(sys, cfg, cell, arr), cfg, cat, capacity=len(arr))
    seed_pts = np.asarray(seed_pts).reshape(len(seed_pts), -1)
    fates, _ = runner.run(seed_pts, quick=np.ones(len(seed_pts), bool))
    return runner.cat.items, np.asarray(fates, int)


def _with_seeds(sys, arr, cfg, cell, cat_json, seed_pts):
    """The catalogue's items of `seeded_fates` (the second wave), without the seeds' fates."""
    return seeded_fates(sys, arr, cfg, cell, cat_json, seed_pts)[0]


def _first_waves(client, systems, arr, cfg, cell):
    """Yield (value index, `value_fates`) in value order: computed here one after another,
    or on the workers of a Dask ``client`` (all submitted at once, taken in order as they
    arrive; a worker that dies is replaced and its values rerun)."""
    if client is None:
        for i, sys in enumerate(systems):
            yield i, value_fates(sys, arr, cfg, cell)
        return
    from .._core.distributed import as_completed_chunks

    done, nxt = {}, 0
    for i, res in as_completed_chunks(client, value_fates, [(s,) for s in systems],
                                      (arr, cfg, cell), keys=list(range(len(systems)))):
        done[i] = res
        while nxt in done:
            yield nxt, done.pop(nxt)
            nxt += 1


#: the runner's knobs `track_attractors` took as flat keywords before `gj.RunnerSettings`
_LEGACY = ("start", "batch", "discover_meshes", "stop_after", "n_keep", "match_tol", "cell",
           "chaos_steps", "lyapunov_meshes")


def track_attractors(system, param: str, values, *, ics=None, grid=None, seeds: int = 4,
                     match_distance: float = 0.3, section: str = "macro",
                     max_meshes: int = 3000, step_tol: float | None = 1e-9,
                     settings: RunnerSettings | None = None, solver=None,
                     amplitude_meshes: int = 64, rng_seed: int = 0,
                     progress: bool = False, client=None, **legacy):
    """Find the attractors of ``system`` at every value of ``param`` and follow them across
    the values: births, deaths, coexistence and basin fractions.

    **Arguments:**
    - ``system``: a `gj.Model`, a `gj.GearPair` (SI parameter names) or a `gj.ForcedSystem`
      (``param`` a key of its args). ``param``: as for `gj.bifurcation`; ``values``: the
      values, processed in the order given (give them descending for a run-down).
    - ``ics``: the number of random initial states (default 256, around the static
      deflection; gear models) or an array (B, d) of states at the start of mesh ``start``;
      or ``grid=((x_lo, x_hi, nx), (v_lo, v_hi, nv))`` for a grid of states. The same states
      serve every value; the basin fractions are fractions of them.
    - ``seeds``: section points of every attractor alive at the previous value that are
      added as extra initial states (not counted in the fractions). They carry the
      identities: an attractor reached by an attractor's seeds is its continuation,
      however far it has moved (see the module's text: mergers, ties).
    - ``match_distance``: where no seed decides (``seeds=0``, or every seed of an
      attractor diverged or unresolved), the largest distance between the Σ_M point sets of
      two attractors at consecutive values for them to be the same attractor: the
      Hausdorff distance divided by max(1, the extent of the two sets) (state units, b for
      a gear model).
    - ``section``, ``max_meshes``, ``step_tol`` and ``settings`` (a `gj.RunnerSettings`,
      the runner's other knobs; flat keywords for them still work, with a
      DeprecationWarning): as for `gj.basin_fractions` (the finding of attractors at one
      value); ``amplitude_meshes``: the window of the DTE amplitude of non-periodic
      attractors.
    - ``step_tol``: for a smooth `gj.ForcedSystem` without ``steps_per_period``, the
      accuracy target of the automatic fixed step (chosen at the first and the last
      value, the larger count serving all; see `gj.basins`; None: the adaptive solver).
      The choice is in the attrs (``integrator``).
    - ``client``: a ``dask.distributed.Client``: the first wave of every value runs on the
      cluster's workers (see below), with the same results as a local run.

    Each value runs in two waves: first the fixed states alone (independent of every other
    value, so the values can run anywhere at once), then the seeds from the previous
    value's attractors, on the first wave's catalogue (they add the attractors whose basin
    the fixed states missed, and their fates give the identities). Only the second, small
    wave goes value after value.

    **Returns:** an ``xarray.Dataset`` with dims (param, attractor), attractor = a global
    identity across values: ``present``, ``label`` ("" where absent), ``fraction`` and
    ``fraction_error`` (binomial; 0 for an attractor reached only from seeds),
    ``micro_period``, ``macro_period``, ``n_clusters``, ``lyapunov``, ``amplitude`` (DTE
    half peak-to-peak, b), ``x_mean``/``x_min``/``x_max`` of its Σ_M points, the points
    themselves ``points_x``/``points_v`` (param, attractor, point; ``points`` (param,
    attractor, point, state) for a state of d ≠ 2); per (param, ic) the
    ``fate`` (global attractor, −1 diverged, −2 unresolved); per value
    ``diverged_fraction``/``unresolved_fraction``. attrs ``events``: a JSON list of births,
    deaths and label changes (type, attractor, param, the neighbouring value, labels; a
    death by merger also ``merged_into``, the attractor it merged into);
    ``runner_settings`` (the `gj.RunnerSettings` it ran with, as JSON).
    Interrupting (Ctrl-C) returns the values finished so far with ``attrs["complete"] = 0``.
    """
    import xarray as xr

    rs = settings_from(settings, legacy, "track_attractors", _LEGACY, section=section,
                       max_meshes=max_meshes, step_tol=step_tol)
    cell = rs.cell
    if not isinstance(param, str):
        raise ValueError(f"param must be a string naming a parameter, got {param!r}")
    vals = _values(values)
    with_parameter(system, param, float(vals[0]))  # checks the name
    models = [with_parameter(system, param, float(v)) for v in vals]
    solver = _common_solver(models, solver)
    sys0 = as_system(models[0], solver)
    arr = tracking_states(sys0, ics, grid, rng_seed)
    seeds = check_tracking(seeds, match_distance, cell)
    check_section(sys0, rs.section, "brute")
    cfg = resolve_settings(rs, sys0, len(arr) + 8 * seeds)
    if client is not None:
        from .._core.distributed import check_client

        check_client(client)
    systems = [as_system(m, solver) for m in models]
    systems, integrator = fixed_step_of_values(systems, arr, rs.step_tol)
    track = Tracker(vals, len(arr), seeds, match_distance, amplitude_meshes)
    bar = _Progress(len(vals), f"track {param}", progress)
    complete = True
    try:
        for i, (fate, cat_json) in _first_waves(client, systems, arr, cfg, cell):
            # the second wave: seeds (classified after one window: they start on or near an
            # attractor) on the first wave's catalogue; the fixed states' fates stand
            pts, owners = track.seed_points()
            items, landed = seeded_fates(systems[i], arr, cfg, cell, cat_json, pts)
            track.add(i, systems[i], cfg, items, fate, landed=(owners, landed))
            bar.step()
    except KeyboardInterrupt:
        complete = False
        warnings.warn(f"track_attractors interrupted: returning the {len(track.rows)} finished "
                      "values", stacklevel=2)
        if not track.rows:
            raise
    ds = _dataset(xr, system, param, vals[: len(track.rows)], arr, track.rows, track.events,
                  track.next_gid, cfg,
                  dict(seeds=seeds, match_distance=float(match_distance), cell=float(cell),
                       amplitude_meshes=int(amplitude_meshes)), complete, integrator)
    ds.attrs["runner_settings"] = rs.to_json()
    return ds


def check_tracking(seeds, match_distance, cell):
    """``seeds`` as an int, after checking it and the two distances."""
    seeds = int(seeds) if isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool) \
        else seeds
    if not isinstance(seeds, int) or seeds < 0:
        raise ValueError(f"seeds must be an integer >= 0 (points per attractor), got {seeds!r}")
    for name, val in (("match_distance", match_distance), ("cell", cell)):
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val) \
                or val <= 0:
            raise ValueError(f"{name} must be a positive number (state units), got {val!r}")
    return seeds


class Tracker:
    """The attractors followed across the values: global identities (``gid``), the rows of
    each value finished so far, and the events (births, deaths, label changes)."""

    def __init__(self, vals, n_states, seeds, match_distance, amplitude_meshes):
        self.vals, self.B, self.seeds = vals, n_states, seeds
        self.match_distance, self.amplitude_meshes = match_distance, amplitude_meshes
        self.rows = []  # per value: ({gid: entry}, fates (B,) in gids, diverged, unresolved)
        self.events = []
        self.prev = {}  # gid -> macro points at the previous value
        self.prev_label = {}
        self.prev_fraction = {}  # gid -> basin fraction at the previous value
        self.next_gid = 0
        self.swings = _swings  # (system, items, start, meshes) -> the amplitude of each item

    def seed_points(self):
        """Up to ``seeds`` section points of every attractor alive at the previous value,
        spread over its points, and the gid each point belongs to: (points, gids)."""
        out, own = [], []
        for g, pts in self.prev.items():
            take = np.unique(np.linspace(0, len(pts) - 1, min(self.seeds, len(pts))).astype(int))
            out.extend(pts[take])
            own.extend([g] * len(take))
        return out, np.asarray(own, int)

    def _identities(self, i, items, landed=None):
        """{local index: gid} for this value's catalogue, by continuation (`_continue`)
        where the seeds' fates ``landed`` = (owner gids, fates) are known, by distance
        alone otherwise; births, deaths and mergers recorded."""
        vals = self.vals
        merged = {}
        if not i:
            ids = {}
        elif landed is None:
            ids = match_attractors(self.prev, items, self.match_distance)
        else:
            owners, fates = landed
            ids, merged = _continue(self.prev, self.prev_fraction, items, owners, fates,
                                    self.match_distance)
        for a in range(len(items)):
            if a not in ids:
                ids[a] = self.next_gid
                self.next_gid += 1
                if i:
                    self.events.append({"type": "birth", "attractor": ids[a],
                                        "param": float(vals[i]), "previous": float(vals[i - 1]),
                                        "label": items[a]["label"]})
        alive = set(ids.values())
        for g in self.prev:
            if g not in alive:
                ev = {"type": "death", "attractor": g, "param": float(vals[i - 1]),
                      "next": float(vals[i]), "label": self.prev_label[g]}
                if g in merged:  # its seeds went to an attractor that another continues
                    ev["merged_into"] = int(merged[g])
                self.events.append(ev)
        return ids

    def add(self, i, sys, cfg, items, fate, landed=None):
        """Record value i: its catalogue ``items``, the fixed states' fates and, where
        known, the seeds' (``landed`` = (owner gid of each seed, its catalogue index or
        fate < 0)): the identities then follow the seeds (`_continue`)."""
        vals = self.vals
        ids = self._identities(i, items, landed)
        self.last_ids = ids  # {catalogue index: gid} of the value just added
        amp = self.swings(sys, items, cfg.start, self.amplitude_meshes) if items else []
        row = {}
        for a, e in enumerate(items):
            g = ids[a]
            if g in self.prev_label and self.prev_label[g] != e["label"]:
                self.events.append({"type": "change", "attractor": g, "param": float(vals[i]),
                                    "previous": float(vals[i - 1]), "from": self.prev_label[g],
                                    "to": e["label"]})
            pts = np.atleast_2d(np.asarray(e["macro"], float))
            n_hit = int(np.sum(fate == a))
            row[g] = {"label": e["label"], "fraction": n_hit / self.B,
                      "micro_period": int(e["micro_period"]),
                      "macro_period": int(e["macro_period"]),
                      "n_clusters": int(e["n_clusters"]), "lyapunov": float(e["lyapunov"]),
                      "amplitude": float(amp[a]), "points": pts}
        lut = np.array([ids[a] for a in range(len(items))] + [-2], int)
        gfate = np.where(fate >= 0, lut[np.clip(fate, 0, len(items))], fate)
        self.rows.append((row, gfate, float(np.mean(fate == DIVERGED_FATE)),
                          float(np.mean(fate == UNRESOLVED_FATE))))
        self.prev = {g: r["points"] for g, r in row.items()}
        self.prev_label = {g: r["label"] for g, r in row.items()}
        self.prev_fraction = {g: r["fraction"] for g, r in row.items()}


def _dataset(xr, system, param, vals, arr, rows, events, n_att, cfg, extra, complete,
             integrator=None):
    import dataclasses

    P, A = len(vals), n_att
    S = max([len(e["points"]) for row, *_ in rows for e in row.values()] + [1])
    present = np.zeros((P, A), bool)
    label = np.full((P, A), "", dtype=object)
    f = {k: np.full((P, A), np.nan) for k in ("fraction", "fraction_error", "lyapunov", "amplitude",
                                               "x_mean", "x_min", "x_max")}
    ints = {k: np.full((P, A), -1, int) for k in ("micro_period", "macro_period", "n_clusters",
                                                    "n_points")}
    D = arr.shape[1]
    pts_all = np.full((P, A, S, D), np.nan)
    B = len(arr)
    for i, (row, _, _, _) in enumerate(rows):
        for g, e in row.items():
            present[i, g] = True
            label[i, g] = e["label"]
            fr = e["fraction"]
            f["fraction"][i, g] = fr
            f["fraction_error"][i, g] = math.sqrt(fr * (1 - fr) / B)
            f["lyapunov"][i, g] = e["lyapunov"]
            f["amplitude"][i, g] = e["amplitude"]
            x = e["points"][:, 0]
            f["x_mean"][i, g], f["x_min"][i, g], f["x_max"][i, g] = x.mean(), x.min(), x.max()
            for k in ("micro_period", "macro_period", "n_clusters"):
                ints[k][i, g] = e[k]
            n = len(e["points"])
            ints["n_points"][i, g] = n
            pts_all[i, g, :n] = e["points"]
    dims = (param, "attractor")
    data = {"present": (dims, present), "label": (dims, label.astype(str)),
            **{k: (dims, v) for k, v in f.items()}, **{k: (dims, v) for k, v in ints.items()},
            **point_vars(dims, pts_all),
            "fate": ((param, "ic"), np.stack([r[1] for r in rows]).astype(np.int32)),
            "diverged_fraction": ((param,), np.array([r[2] for r in rows])),
            "unresolved_fraction": ((param,), np.array([r[3] for r in rows]))}
    ds = xr.Dataset(data, coords={param: vals, "attractor": np.arange(A), "point": np.arange(S),
                                  "ic": np.arange(B), **ic_coords(arr)})
    ds.attrs.update(result_attrs(
        "tracking", system, complete=complete, param=param, events=json.dumps(events),
        **({"integrator": integrator} if integrator else {}),
        n_ics=int(B), settings=json.dumps({**dataclasses.asdict(cfg), **extra}),
        units="x, v and amplitude nondimensional (units of b) for a gear model"))
    return ds

