"""Safe operating zones: the attractors of a gear pair over two parameters (speed and load),
the basin stability of the desired (smooth) motion and the severity of the worst one.

At every point of the (p1, p2) grid the attractors are found from one fixed set of initial
states by the basins' early-stopping brute force on the device-resident runner (the same
catalogue, classification and fractions as `gj.basin_fractions`), and followed along p1
row by row as `gj.track_attractors` follows them (a row is a run-up over p1 at one value
of p2): identity by continuation, an attractor being the continuation of the previous
point's attractor whose seeds landed on it, however far it has moved; distance decides
only between candidates. The rows are independent of each other — the unit of work that
runs on a Dask worker and the unit that is kept on disk for a resume. Attractor
identities are then joined across rows by distance at every p1 (closest pairs first, up
to ``match_distance``); two identities are joined only if they never coexist at one
point, so a branch keeps one number over the map.

The *basin stability* of an attractor is its basin fraction over the fixed states (Menck
et al., Nature Physics 9, 2013): the probability that a random state of the sampled region
ends on it. The safe mask and the desired attractor are decided afterwards from the
stored attractors (`assess_map`), so new thresholds need no new run.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings

import numpy as np

from .._analyses.basins import check_section, ic_coords, point_vars, resolve_settings
from .._analyses.basins.settings import RunnerSettings, settings_from
from .._analyses.common import (
    ChunkStore,
    Progress,
    check_values,
    common_solver,
    describe,
    result_attrs,
)
from .._analyses.tracking import (
    Tracker,
    check_tracking,
    fixed_step_of_values,
    match_attractors,
    seeded_fates,
    tracking_states,
    value_fates,
)
from .._core import validate as _validate
from .._core.engine import pow2ceil
from .._systems.base import as_system, with_parameter
from .._systems.capabilities import (
    AbstractClearances,
    AbstractObservable,
    contact_columns,
    contact_points,
    step_extremes,
)

__all__ = ["operating_map", "assess_map"]

#: the thresholds `assess_map` knows, with what each bounds
THRESHOLDS = {
    "basin_stability": "the smallest basin stability of the desired attractor",
    "amplitude": "the largest amplitude of the observable (the DTE of a gear) of the desired "
                 "attractor (state units)",
    "impacts": "the most back-side impacts per mesh of the desired attractor",
    "worst_amplitude": "the largest amplitude of the observable of any attractor at the point",
    "worst_impacts": "the most back-side impacts per mesh of any attractor at the point",
}
_CONTACT_THRESHOLDS = ("impacts", "worst_impacts")
_AMPLITUDE_THRESHOLDS = ("amplitude", "worst_amplitude")


def _at(system, p1, v1, p2, v2):
    """``system`` at (p1 = v1, p2 = v2): for a `gj.GearPair` the SI fields are set on the
    pair before it is made nondimensional, so that a field the scaling depends on (k0,
    m_eq) and one it scales (ω_m) combine correctly."""
    from .._core.gearpair import GearPair
    from .._systems.gear import PAIR_SCALARS

    if isinstance(system, GearPair):
        if p1 in PAIR_SCALARS:
            return with_parameter(system.replace(**{p1: float(v1)}), p2, v2)
        if p2 in PAIR_SCALARS:
            return with_parameter(system.replace(**{p2: float(v2)}), p1, v1)
    return with_parameter(with_parameter(system, p1, v1), p2, v2)


def _attractor_stats(sys, items, start, meshes, spm):
    """Per catalogue entry, from its first Σ_M point: the DTE amplitude (half the
    peak-to-peak of x̄, ``spm`` samples per mesh), the contact fractions (A, 3) (in
    contact, contact lost, back side) and the back-side impacts per mesh (A,), over whole
    periods (the micro period repeated to at least 16 meshes) for a periodic entry and over
    ``meshes`` meshes otherwise. Contact NaN for a system without contact states."""
    A = len(items)
    amp = np.full(A, np.nan)
    contact, impacts = np.full((A, len(contact_columns(sys))), np.nan), np.full(A, np.nan)
    groups: dict[int, list[int]] = {}
    for a, e in enumerate(items):
        p = int(e["micro_period"]) if e["periodic"] else 0
        groups.setdefault(p * -(-16 // p) if p else int(meshes), []).append(a)
    for W, idx in groups.items():
        y = np.stack([np.atleast_2d(np.asarray(items[a]["macro"]))[0] for a in idx])
        pad = np.zeros((pow2ceil(len(idx)), y.shape[1]))  # few shapes, little padding
        pad[: len(idx)] = y
        # the states at every step of the window, then every step sampled at once
        pts, _, c, imp = contact_points(sys, pad, start, W, 1)
        starts = np.asarray(pts)[: len(idx)].reshape(-1, y.shape[1])
        N = len(starts)
        flat = np.zeros((pow2ceil(N), y.shape[1]))
        flat[:N] = np.where(np.isfinite(starts), starts, 0.0)
        ks = np.zeros(len(flat), np.int64)
        ks[:N] = np.tile(start + np.arange(W), len(idx))
        hi, lo = (np.asarray(v)[:N].reshape(len(idx), W) for v in step_extremes(sys, flat, ks, spm))
        bad = ~np.all(np.isfinite(starts.reshape(len(idx), W, -1)), axis=(1, 2))
        amp[idx] = np.where(bad, np.nan, 0.5 * (hi.max(1) - lo.min(1)))
        if isinstance(sys, AbstractClearances):
            contact[idx] = np.asarray(c)[: len(idx)]
            impacts[idx] = np.asarray(imp)[: len(idx)]
    return amp, contact, impacts


def _row(systems, arr, cfg, cell, seeds, match_distance, amplitude_meshes, spm, bar=None):
    """One row of the map: the systems of every p1 value at one p2 value, their attractors
    found from the states ``arr`` and tracked along p1. Returns (fates (P1, B) in row-local
    identities, diverged (P1,), unresolved (P1,), the attractors as JSON: per p1 value a
    list of entries with their row-local ``gid``, by continuation: `Tracker.add` with
    the seeds' fates). A pure function of its arguments: the same here or on a Dask
    worker, and independent of every other row."""
    track = Tracker(np.arange(len(systems), dtype=float), len(arr), seeds, match_distance,
                    amplitude_meshes)
    out = []
    for i, sys in enumerate(systems):
        fate, cat_json = value_fates(sys, arr, cfg, cell)
        # the seeds of every attractor of the previous point, on the fixed states'
        # catalogue: where they land is the identity (as gj.track_attractors)
        pts, owners = track.seed_points()
        items, landed = seeded_fates(sys, arr, cfg, cell, cat_json, pts)
        amp, contact, impacts = _attractor_stats(sys, items, cfg.start, amplitude_meshes, spm)
        track.swings = lambda *_, amp=amp: amp
        track.add(i, sys, cfg, items, fate, landed=(owners, landed))
        row = track.rows[-1][0]
        point = []
        for a, g in sorted(track.last_ids.items(), key=lambda t: t[1]):
            e = row[g]
            point.append({"gid": int(g), **{k: v for k, v in e.items() if k != "points"},
                          "contact": [float(c) for c in contact[a]], "impacts": float(impacts[a]),
                          "points": np.asarray(e["points"], float).tolist()})
        out.append(point)
        if bar is not None:
            bar.step()
    fates = np.stack([r[1] for r in track.rows]).astype(np.int32)
    return (fates, np.array([r[2] for r in track.rows]), np.array([r[3] for r in track.rows]),
            json.dumps(out))


def _read_row(p):
    with np.load(p, allow_pickle=False) as z:
        return z["fate"], z["diverged"], z["unresolved"], str(z["attractors"])


class _Joined:
    """Union-find over the row-local identities (row j, gid) with their points of presence:
    two identities are joined only if they are never present at the same point."""

    def __init__(self):
        self.parent, self.cols = {}, {}

    def add(self, node, col):
        self.parent.setdefault(node, node)
        self.cols.setdefault(node, set()).add((node[0], col))

    def root(self, n):
        while self.parent[n] != n:
            self.parent[n] = self.parent[self.parent[n]]
            n = self.parent[n]
        return n

    def join(self, a, b):
        ra, rb = self.root(a), self.root(b)
        if ra == rb or self.cols[ra] & self.cols[rb]:
            return
        ra, rb = min(ra, rb), max(ra, rb)
        self.parent[rb] = ra
        self.cols[ra] |= self.cols.pop(rb)


def _join_rows(rows, P1, match_distance):
    """Global identities for the row-local ones: {(row, gid): global index}, numbered in
    order of first appearance (row by row, p1 by p1). Rows that are missing (an interrupted
    run) join nothing."""
    uf = _Joined()
    for j, rj in rows.items():
        for i in range(P1):
            for e in rj[i]:
                uf.add((j, e["gid"]), i)
    for j in sorted(rows):
        if j - 1 not in rows:
            continue
        for i in range(P1):
            prev = {(j - 1, e["gid"]): np.asarray(e["points"], float) for e in rows[j - 1][i]}
            items = [{"macro": e["points"]} for e in rows[j][i]]
            for a, node in match_attractors(prev, items, match_distance).items():
                uf.join(node, (j, rows[j][i][a]["gid"]))
    gid: dict[tuple, int] = {}
    for j in sorted(rows):
        for i in range(P1):
            for e in rows[j][i]:
                r = uf.root((j, e["gid"]))
                gid.setdefault(r, len(gid))
    return {n: gid[uf.root(n)] for n in uf.parent}


#: the runner's knobs `operating_map` took as flat keywords before `gj.RunnerSettings`
_LEGACY = ("start", "discover_meshes", "stop_after", "n_keep", "match_tol", "cell",
           "chaos_steps", "lyapunov_meshes")


def operating_map(system, params: dict, *, ics=None, grid=None, desired="smooth",
                  thresholds: dict | None = None, seeds: int = 4, match_distance: float = 0.3,
                  section: str = "macro", max_meshes: int = 3000,
                  step_tol: float | None = 1e-9, settings: RunnerSettings | None = None,
                  solver=None,
                  amplitude_meshes: int = 64, amplitude_samples: int = 32, rng_seed: int = 0,
                  progress: bool = False, client=None, directory=None, **legacy):
    """The attractor map of ``system`` over two parameters: which motions exist where, how
    much of the state space each takes, the basin stability of the desired (smooth) motion
    and a safe mask.

    **Arguments:**
    - ``system``: a `gj.GearPair` (SI parameter names, e.g. ``omega_m`` and ``Fm``), a
      `gj.Model` (``Omega``, ``Fm``) or any system (any two of its own parameter names).
      The amplitudes are its observable's (`gj.AbstractObservable`; the first state
      component where it declares none, and then amplitude thresholds are refused), the
      contact statistics and impact thresholds need `gj.AbstractClearances`.
    - ``params``: ``{p1: values, p2: values}`` (two names, in this order the dims of the
      result). Each row of the map runs over p1 at one value of p2, the attractors tracked
      along p1 (give p1 the speed: a row is then a run-up).
    - ``ics`` (the number of random states, default 256, around the static deflection; or
      an array (B, d)) or ``grid=((x_lo, x_hi, nx), (v_lo, v_hi, nv))``: the fixed states
      every point starts from; the basin fractions are fractions of them.
    - ``desired`` and ``thresholds``: which attractor is wanted and what makes a point safe
      (see `assess_map`, which applies them; they are not part of the stored run).
    - ``seeds``, ``match_distance``: as for `gj.track_attractors` (along a row, the seeds'
      fates carry the identities and the distance decides only where they do not; the
      distance alone joins the rows); ``section``, ``max_meshes``, ``step_tol`` and
      ``settings`` (a `gj.RunnerSettings`; flat keywords for its other knobs still work,
      with a DeprecationWarning) as for `gj.basin_fractions`. The amplitude and contact
      statistics of each attractor are taken over whole periods of a periodic
      attractor (at least 16 meshes) and over ``amplitude_meshes`` meshes of another, the
      amplitude from ``amplitude_samples`` samples per mesh (32: within 0.5 % of the peak
      of a motion at the mesh frequency).
    - Seeds (points of every attractor of the previous point) run at every point after
      the fixed states, on their catalogue: they find an attractor whose basin the fixed
      states missed, and where they land gives the identities.
    - ``client``: a ``dask.distributed.Client``: the rows run on its workers, with the same
      map bit for bit (a worker that dies is replaced and its rows rerun).
    - ``directory``: each finished row is kept there (``chunk_NNNN.npz``) and a rerun with
      the same settings reads the finished rows back instead of recomputing them.

    **Returns:** an ``xarray.Dataset`` with dims (p1, p2, attractor), the attractor a global
    identity over the map: ``present``, ``label``, ``fraction`` and ``fraction_error``
    (binomial), ``amplitude`` (DTE half peak-to-peak), ``contact_loss`` and
    ``back_contact`` (fractions of the time: the largest any clearance spends free — the
    mesh's lost contact, a bearing's play — and the mesh's back-side contact; see
    `loss_and_back`), ``impacts`` (back-side impacts per mesh),
    ``lyapunov``, ``micro_period``, ``macro_period``, ``n_clusters``, the Σ_M points; per
    (p1, p2) ``n_attractors``, ``chaos``, ``diverged_fraction``, ``unresolved_fraction``,
    ``computed`` (False for rows an interrupted run did not finish) and what `assess_map` adds
    (``desired``, ``basin_stability`` ± ``basin_stability_error``, ``worst``,
    ``worst_amplitude``, ``worst_impacts``, ``safe``); per (p1, p2, ic) the ``fate``;
    ``attrs["runner_settings"]``, the `gj.RunnerSettings` it ran with (JSON).
    Interrupting (Ctrl-C) returns the finished rows with ``attrs["complete"] = 0``.
    """
    import xarray as xr

    rs = settings_from(settings, legacy, "operating_map", _LEGACY, section=section,
                       max_meshes=max_meshes, step_tol=step_tol)
    (p1, v1), (p2, v2) = _check_params(params)
    for name in (p1, p2):
        with_parameter(system, name, float((v1 if name == p1 else v2)[0]))  # checks the name
    models = [[_at(system, p1, a, p2, b) for a in v1] for b in v2]
    flat = [m for row in models for m in row]
    solver = common_solver(flat, solver)
    systems = [as_system(m, solver) for m in flat]
    sys0 = systems[0]
    arr = tracking_states(sys0, ics, grid, rng_seed)
    seeds = check_tracking(seeds, match_distance, rs.cell)
    check_section(sys0, rs.section, "brute")
    _check_assess_of(sys0, desired, thresholds)
    cfg = resolve_settings(rs, sys0, len(arr) + 8 * seeds)
    systems, integrator = fixed_step_of_values(systems, arr, rs.step_tol)
    P1, P2 = len(v1), len(v2)
    rows_sys = [systems[j * P1:(j + 1) * P1] for j in range(P2)]
    amplitude_samples = _validate.count("amplitude_samples", amplitude_samples, 2)
    amplitude_meshes = _validate.count("amplitude_meshes", amplitude_meshes, 1)
    extra = dict(seeds=seeds, match_distance=float(match_distance), cell=rs.cell,
                 amplitude_meshes=amplitude_meshes, amplitude_samples=amplitude_samples)
    store = None
    if directory is not None:
        import dataclasses

        key = {"params": {p1: v1.tolist(), p2: v2.tolist()}, "settings": dataclasses.asdict(cfg),
               **extra, "ics": hashlib.sha256(np.ascontiguousarray(arr).tobytes()).hexdigest(),
               "system": hashlib.sha256(describe(system).encode()).hexdigest()}
        store = ChunkStore(directory, json.dumps(key, sort_keys=True), what="map rows")
    if client is not None:
        from .._core.distributed import check_client

        check_client(client)
    bar = Progress(P1 * P2, f"map {p1} x {p2}", progress)
    rows, complete = {}, True
    try:
        todo = []
        for j in range(P2):
            got = None if store is None else store.read(j, _read_row)
            if got is None:
                todo.append(j)
            else:
                rows[j] = got
                bar.step(P1)
        args = (arr, cfg, rs.cell, seeds, float(match_distance), int(amplitude_meshes),
                int(amplitude_samples))
        if client is None:
            gen = ((j, _row(rows_sys[j], *args, bar)) for j in todo)
        else:
            from .._core.distributed import as_completed_chunks

            gen = as_completed_chunks(client, _row, [(rows_sys[j],) for j in todo], args,
                                      keys=todo)
        for j, res in gen:
            if store is not None:
                store.write(j, lambda tmp, res=res: np.savez(
                    tmp, fate=res[0], diverged=res[1], unresolved=res[2],
                    attractors=np.asarray(res[3])))
            rows[j] = res
            if client is not None:
                bar.step(P1)
    except KeyboardInterrupt:
        complete = False
        warnings.warn(f"operating_map interrupted: returning the {len(rows)} finished rows of "
                      f"{P2}" + (" (kept in the directory)" if store is not None else ""),
                      stacklevel=2)
        if not rows:
            raise
    finally:
        bar.close()
    ds = _dataset(xr, system, sys0, p1, v1, p2, v2, arr, rows, float(match_distance), cfg,
                  extra, complete, integrator)
    ds.attrs["runner_settings"] = rs.to_json()
    return assess_map(ds, desired=desired, thresholds=thresholds)


def _check_params(params):
    if not isinstance(params, dict) or len(params) != 2:
        raise ValueError(f"params must be a dict of two parameter names with their values, "
                         f"{{p1: values, p2: values}}, got {params!r}")
    (p1, v1), (p2, v2) = params.items()
    for name in (p1, p2):
        if not isinstance(name, str):
            raise ValueError(f"params keys must be parameter names (strings), got {name!r}")
    if p1 == p2:
        raise ValueError(f"params must name two different parameters, got {p1!r} twice")
    out = []
    for name, vals in ((p1, v1), (p2, v2)):
        try:
            out.append((name, check_values(vals)))
        except ValueError as e:
            raise ValueError(f"params[{name!r}]: {e}") from None
    return out


def _dataset(xr, system, sys0, p1, v1, p2, v2, arr, raw, match_distance, cfg, extra, complete,
             integrator):
    import dataclasses

    P1, P2, B = len(v1), len(v2), len(arr)
    rows = {j: json.loads(r[3]) for j, r in raw.items()}
    gid = _join_rows(rows, P1, match_distance)
    A = max(gid.values(), default=-1) + 1
    S = max([len(e["points"]) for rj in rows.values() for pt in rj for e in pt] + [1])
    D = arr.shape[1]
    shape = (P1, P2, A)
    f = {k: np.full(shape, np.nan) for k in ("fraction", "fraction_error", "amplitude",
                                              "contact_loss", "back_contact", "impacts",
                                              "lyapunov")}
    ints = {k: np.full(shape, -1, int) for k in ("micro_period", "macro_period", "n_clusters",
                                                  "n_points")}
    present = np.zeros(shape, bool)
    label = np.full(shape, "", dtype=object)
    pts_all = np.full(shape + (S, D), np.nan)
    fate = np.full((P1, P2, B), -2, np.int32)
    computed = np.zeros((P1, P2), bool)
    dv = np.full((P1, P2), np.nan)
    un = np.full((P1, P2), np.nan)
    for j, rj in rows.items():
        fj, dj, uj, _ = raw[j]
        computed[:, j] = True
        dv[:, j], un[:, j] = dj, uj
        for i in range(P1):
            lut = {}
            for e in rj[i]:
                g = gid[(j, e["gid"])]
                lut[e["gid"]] = g
                present[i, j, g] = True
                label[i, j, g] = e["label"]
                fr = e["fraction"]
                f["fraction"][i, j, g] = fr
                f["fraction_error"][i, j, g] = math.sqrt(fr * (1 - fr) / B)
                f["amplitude"][i, j, g] = e["amplitude"]
                f["contact_loss"][i, j, g], f["back_contact"][i, j, g] = loss_and_back(
                    e["contact"])
                f["impacts"][i, j, g] = e["impacts"]
                f["lyapunov"][i, j, g] = e["lyapunov"]
                for k in ("micro_period", "macro_period", "n_clusters"):
                    ints[k][i, j, g] = e[k]
                p = np.asarray(e["points"], float).reshape(-1, D)
                ints["n_points"][i, j, g] = len(p)
                pts_all[i, j, g, : len(p)] = p
            row_fate = np.asarray(fj[i])
            table = np.array([lut.get(k, -2) for k in range(max(lut, default=-1) + 1)] + [-2])
            fate[i, j] = np.where(row_fate >= 0, table[np.clip(row_fate, 0, len(table) - 1)],
                                  row_fate)
    dims = (p1, p2, "attractor")
    lab = label.astype(str)
    data = {"present": (dims, present), "label": (dims, lab),
            **{k: (dims, v) for k, v in f.items()}, **{k: (dims, v) for k, v in ints.items()},
            **point_vars(dims, pts_all),
            "n_attractors": ((p1, p2), present.sum(-1).astype(np.int32)),
            "chaos": ((p1, p2), np.any(lab == "chaos", axis=-1)),
            "computed": ((p1, p2), computed),
            "diverged_fraction": ((p1, p2), dv), "unresolved_fraction": ((p1, p2), un),
            "fate": ((p1, p2, "ic"), fate)}
    ds = xr.Dataset(data, coords={p1: v1, p2: v2, "attractor": np.arange(A),
                                  "point": np.arange(S), "ic": np.arange(B), **ic_coords(arr)})
    ds.attrs.update(result_attrs(
        "operating_map", system, prepared=sys0, complete=complete, p1=p1, p2=p2, n_ics=int(B),
        has_contact=int(isinstance(sys0, AbstractClearances)),
        has_observable=int(isinstance(sys0, AbstractObservable)),
        observable=(sys0.observable_name if isinstance(sys0, AbstractObservable)
                    else "the first state component (no gj.AbstractObservable declared)"),
        settings=json.dumps({**dataclasses.asdict(cfg), **extra}),
        **({"integrator": integrator} if integrator else {}),
        units="x, v and amplitude nondimensional (units of b) for a gear model"))
    return ds


# ---------------------------------------------------------------------------------------
# the desired attractor and the safe mask
# ---------------------------------------------------------------------------------------
def _check_assess(has_contact, what, desired, thresholds, observable=True):
    """The thresholds checked (a dict of floats): a ValueError naming the field for bad
    input, and one naming the capability a threshold needs where the system (``what``)
    lacks it: the contact thresholds `gj.AbstractClearances` (``has_contact``), the
    amplitude thresholds `gj.AbstractObservable` (``observable``)."""
    if not (desired == "smooth" or callable(desired)):
        raise ValueError(f"desired must be 'smooth' or a callable (attractor statistics -> "
                         f"bool), got {desired!r}")
    th = {"basin_stability": 0.9} if thresholds is None else thresholds
    if not isinstance(th, dict):
        raise ValueError(f"thresholds must be a dict with keys among {sorted(THRESHOLDS)}, "
                         f"got {thresholds!r}")
    out = {}
    for k, val in th.items():
        if k not in THRESHOLDS:
            raise ValueError(f"unknown threshold {k!r}; allowed: "
                             + "; ".join(f"{n} ({d})" for n, d in THRESHOLDS.items()))
        if val is None:
            continue
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val) \
                or val < 0 or (k == "basin_stability" and val > 1):
            allowed = "a number in [0, 1]" if k == "basin_stability" else "a number >= 0"
            raise ValueError(f"thresholds[{k!r}] must be {allowed} ({THRESHOLDS[k]}), got {val!r}")
        if k in _CONTACT_THRESHOLDS and not has_contact:
            raise ValueError(f"thresholds[{k!r}] cannot apply: {what} has no contact states "
                             "(impacts need the capability gj.AbstractClearances, which it "
                             "does not declare)")
        if k in _AMPLITUDE_THRESHOLDS and not observable:
            raise ValueError(f"thresholds[{k!r}] cannot apply: {what} declares no observable "
                             "(a severity's amplitude is the observable's: the capability "
                             "gj.AbstractObservable, which it does not declare)")
        out[k] = float(val)
    return out


def _check_assess_of(sys, desired, thresholds):
    """`_check_assess` for a prepared system: its capabilities decide which thresholds
    apply."""
    return _check_assess(isinstance(sys, AbstractClearances), type(sys).__name__, desired,
                         thresholds, observable=isinstance(sys, AbstractObservable))


def loss_and_back(contact) -> tuple[float, float]:
    """(contact_loss, back_contact) of an attractor's contact row (the clearances' three
    columns side by side): the largest fraction of time any clearance spends free (the
    mesh's lost contact, a bearing's play: every clearance that opens rattles), and the
    first clearance's (the mesh's) third column, back-side contact. One clearance, the gear
    mesh: its lost and back columns."""
    c = np.asarray(contact, float).reshape(-1, 3)
    return float(np.max(c[:, 1])), float(c[0, 2])


def is_smooth(stats, has_contact) -> bool:
    """MODEL.md §7's smooth attractor: periodic on Σ_M and, for a system with contact
    states, no contact loss and no back-side contact over its window."""
    return stats["macro_period"] >= 1 and (not has_contact or (
        stats["contact_loss"] == 0 and stats["back_contact"] == 0))


def _stats(ds, i, j, a):
    """The statistics of attractor a at point (i, j) that a ``desired`` callable sees."""
    keys = ("label", "fraction", "amplitude", "contact_loss", "back_contact", "impacts",
            "lyapunov", "micro_period", "macro_period", "n_clusters")
    out = {}
    for k in keys:
        v = ds[k].values[i, j, a]
        out[k] = str(v) if k == "label" else (int(v) if k.endswith(("period", "clusters"))
                                              else float(v))
    return out


def assess_map(ds, *, desired="smooth", thresholds: dict | None = None):
    """The desired attractor, its basin stability and the safe mask of an `operating_map`
    result, decided from its stored attractors (a new decision needs no new run).

    - ``desired="smooth"`` (MODEL.md §7): at each point, the smallest-amplitude attractor
      that is periodic on Σ_M and keeps contact (no loss of contact and no back-side
      contact over its window; for a system without contact states, the smallest-amplitude
      periodic attractor). A callable receives each
      attractor's statistics (a dict: label, fraction, amplitude, contact_loss,
      back_contact, impacts, lyapunov, micro_period, macro_period, n_clusters) and returns
      True for an acceptable one; the smallest-amplitude acceptable attractor is the
      desired one. A point where no attractor qualifies has ``desired = −1``, basin
      stability 0 and is not safe ("no desired attractor", counted in
      ``attrs["no_desired"]``).
    - ``thresholds`` (default ``{"basin_stability": 0.9}``): a point is safe when it has a
      desired attractor and every threshold given holds: ``basin_stability`` (its smallest
      basin stability), ``amplitude``, ``impacts`` (the largest of the desired attractor),
      ``worst_amplitude``, ``worst_impacts`` (the largest over every attractor at the
      point). Points of rows not computed are never safe.

    **Returns** a copy of ``ds`` with ``desired``, ``basin_stability``,
    ``basin_stability_error``, ``worst`` (the attractor of largest amplitude),
    ``worst_amplitude``, ``worst_impacts`` and ``safe`` over (p1, p2); the thresholds in
    ``attrs["thresholds"]``.
    """
    p1, p2 = ds.attrs["p1"], ds.attrs["p2"]
    contact = bool(ds.attrs["has_contact"])
    th = _check_assess(contact, "this system", desired, thresholds,
                       observable=bool(ds.attrs.get("has_observable", 1)))
    present = ds["present"].values
    P1, P2, A = present.shape
    amp = np.where(present, ds["amplitude"].values, np.nan)
    imp = np.where(present, ds["impacts"].values, np.nan)
    want = np.full((P1, P2), -1, np.int32)
    for i, j in zip(*np.nonzero(present.any(-1))):
        ok = []
        for a in np.flatnonzero(present[i, j]):
            s = _stats(ds, i, j, a)
            if desired == "smooth":
                good = is_smooth(s, contact)
            else:
                good = bool(desired(s))
            if good:
                ok.append(a)
        if ok:
            want[i, j] = min(ok, key=lambda a: (amp[i, j, a], a))
    has = want >= 0

    def of_desired(v, empty):
        out = np.full((P1, P2), empty)
        i, j = np.nonzero(has)
        out[i, j] = v[i, j, want[i, j]]
        return out

    bs = of_desired(np.nan_to_num(ds["fraction"].values), 0.0)
    B = int(ds.attrs["n_ics"])
    bse = np.sqrt(bs * (1 - bs) / B)
    any_att = present.any(-1)
    worst = np.full((P1, P2), -1, np.int32)
    w_amp, w_imp = np.full((P1, P2), np.nan), np.full((P1, P2), np.nan)
    for i, j in zip(*np.nonzero(any_att)):
        on = np.flatnonzero(present[i, j])
        worst[i, j] = on[np.argmax(np.nan_to_num(amp[i, j, on], nan=np.inf))]
        w_amp[i, j] = np.max(np.nan_to_num(amp[i, j, on], nan=np.inf))
        w_imp[i, j] = np.max(imp[i, j, on]) if contact else np.nan
    safe = has & ds["computed"].values
    if "basin_stability" in th:
        safe &= bs >= th["basin_stability"]
    if "amplitude" in th:
        safe &= of_desired(np.nan_to_num(amp, nan=np.inf), np.inf) <= th["amplitude"]
    if "impacts" in th:
        safe &= of_desired(np.nan_to_num(imp, nan=np.inf), np.inf) <= th["impacts"]
    if "worst_amplitude" in th:
        safe &= np.nan_to_num(w_amp, nan=np.inf) <= th["worst_amplitude"]
    if "worst_impacts" in th:
        safe &= np.nan_to_num(w_imp, nan=np.inf) <= th["worst_impacts"]
    out = ds.copy()
    dims = (p1, p2)
    out["desired"] = (dims, want)
    out["basin_stability"] = (dims, bs)
    out["basin_stability_error"] = (dims, bse)
    out["worst"] = (dims, worst)
    out["worst_amplitude"] = (dims, w_amp)
    out["worst_impacts"] = (dims, w_imp)
    out["safe"] = (dims, safe)
    out.attrs["thresholds"] = json.dumps(th)
    out.attrs["desired_rule"] = desired if isinstance(desired, str) else \
        getattr(desired, "__name__", "callable")
    out.attrs["no_desired"] = int(np.sum(~has & ds["computed"].values))
    return out
