"""The tolerance study: how the accuracy grade of the gears moves the dynamics — over many
manufactured gear sets of each ISO 1328-1 class, the combination period r, whether the
smooth period-1 motion is the only attractor, and the basin stability of the smooth motion.

Each (grade, set) is one unit of work, a pure function of its arguments (a Dask task, a
file in the ``directory`` for a resume): the set's deviations drawn by `gj.pitch.from_grade`
(set j of a class uses seeds 2(seed + j) and 2(seed + j) + 1 for pinion and wheel, the sets
of `gj.pitch.grade_statistics`), then at every operating point the attractors found from
the fixed states (`gj.basin_fractions`'s early-stopping brute force) with their amplitude
and contact statistics.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from typing import Any

import numpy as np

from .._analyses.basins import Catalogue, check_section, resolve_settings
from .._analyses.basins.settings import RunnerSettings, settings_from
from .._analyses.common import ChunkStore, Progress, describe, initial_states, result_attrs
from .._analyses.tracking import value_fates
from .._core import validate as _validate
from .._systems.base import as_system, with_parameter
from .._systems.capabilities import AbstractClearances
from .operating import _attractor_stats, _check_assess_of, is_smooth

__all__ = ["tolerance_study"]

PERFECT = "perfect"


def _base_pair(gears, torque, speed, damping_ratio):
    """(the pair without pitch deviations, its drawing) from a `gj.GearGeometry` (with
    ``torque`` and ``speed``) or a `gj.GearPair` that records its drawing."""
    from .._core.gearpair import GearPair
    from .._core.geometry import GearGeometry

    if isinstance(gears, GearGeometry):
        missing = [n for n, v in (("torque", torque), ("speed", speed)) if v is None]
        if missing:
            raise ValueError("a tolerance study of a gj.GearGeometry needs "
                             f"{' and '.join(missing)} (torque [N m] and speed [rad/s] of the "
                             "pinion, as for GearPair.from_geometry)")
        pair = GearPair.from_geometry(gears, torque=torque, speed=speed,
                                      damping_ratio=damping_ratio)
        return pair, gears
    if isinstance(gears, GearPair):
        if not gears.geometry:
            raise ValueError("the gj.GearPair has no drawing (its geometry field is empty): the "
                             "accuracy grades need the gears' sizes; give a gj.GearGeometry or a "
                             "pair made by GearPair.from_geometry")
        g = GearGeometry.from_json(gears.geometry)
        return gears.replace(delta_p=np.zeros(g.teeth[0]), delta_g=np.zeros(g.teeth[1])), g
    raise TypeError(f"gears must be a gj.GearGeometry or a gj.GearPair made from one, got "
                    f"{type(gears).__name__}")


def _check_grades(grades):
    if isinstance(grades, (int, str)):
        grades = [grades]
    out: list[int | str] = []
    for g in grades:
        if g == PERFECT:
            out.append(PERFECT)
        elif isinstance(g, (int, np.integer)) and not isinstance(g, bool) and 1 <= int(g) <= 11:
            out.append(int(g))
        else:
            raise ValueError("grades must be ISO 1328-1:2013 flank tolerance classes (integers 1 "
                             f"to 11) or 'perfect' (no deviations), got {g!r}")
    if not out:
        raise ValueError("grades is empty: give at least one class")
    if len(set(out)) != len(out):
        raise ValueError(f"grades must not repeat a class, got {out}")
    return out


def _check_points(points):
    """The operating points as a list of {name: value} dicts."""
    pts = [points] if isinstance(points, dict) else list(points)
    if not pts or not all(isinstance(p, dict) and p for p in pts):
        raise ValueError("points must be a dict of parameter values (one operating point) or a "
                         "list of such dicts, e.g. {'omega_m': 1.7e4, 'Fm': 300.0}, got "
                         f"{points!r}")
    for p in pts:
        for k, v in p.items():
            if not isinstance(k, str) or isinstance(v, bool) or not isinstance(v, (int, float)) \
                    or not math.isfinite(v):
                raise ValueError(f"points: every entry must be a parameter name and a finite "
                                 f"number, got {k!r}: {v!r}")
    return pts


def _at_point(pair, point):
    """The nondimensional model of ``pair`` at an operating point: SI fields of the pair
    (omega_m, Fm [N], …) set on the pair, the other names (Omega, kappa1, …) on its model."""
    from .._systems.gear import PAIR_SCALARS

    si = {k: float(v) for k, v in point.items() if k in PAIR_SCALARS}
    model = pair.replace(**si).nondim() if si else pair.nondim()
    for k, v in point.items():
        if k not in si:
            model = with_parameter(model, k, float(v))
    return model


def _set_deviations(geometry, grade, j, seed):
    from .._core.pitch import from_grade

    if grade == PERFECT:
        return np.zeros(geometry.teeth[0]), np.zeros(geometry.teeth[1])
    return tuple(from_grade(geometry, grade, gear, 2 * (seed + j) + gear) for gear in (0, 1))


def _one_set(pair, geometry, grade, j, seed, points, arr, cfg_kw, cell, meshes, spm):
    """One manufactured set at every operating point. Returns (r, JSON: per point the
    attractors (label, fraction, amplitude, contact loss, back contact, impacts, periods)
    and the diverged and unresolved fractions). Pure: the same here or on a Dask worker."""
    from .._core.pitch import combination_period

    dp, dg = _set_deviations(geometry, grade, j, seed)
    p = pair.replace(delta_p=dp, delta_g=dg)
    out = []
    for point in points:
        sys = as_system(_at_point(p, point))
        cfg = resolve_settings(sys=sys, **cfg_kw)
        fate, cat_json = value_fates(sys, arr, cfg, cell)
        items = Catalogue.from_json(cat_json).items
        amp, contact, impacts = _attractor_stats(sys, items, cfg.start, meshes, spm)
        out.append({"attractors": [
            {"label": e["label"], "fraction": float(np.mean(fate == a)), "amplitude": float(amp[a]),
             "contact_loss": float(contact[a, 1]), "back_contact": float(contact[a, 2]),
             "impacts": float(impacts[a]), "micro_period": int(e["micro_period"]),
             "macro_period": int(e["macro_period"]), "n_clusters": int(e["n_clusters"]),
             "lyapunov": float(e["lyapunov"])} for a, e in enumerate(items)],
            "diverged": float(np.mean(fate == -1)), "unresolved": float(np.mean(fate == -2))})
    return int(combination_period(dp, dg)), json.dumps(out)


#: the runner's knobs `tolerance_study` took as flat keywords before `gj.RunnerSettings`
_LEGACY = ("discover_meshes", "stop_after", "n_keep", "match_tol", "cell", "chaos_steps",
           "lyapunov_meshes")


def _key_settings(rs, n_states):
    """The runner's settings in the resume key of a directory, as they were written before
    `gj.RunnerSettings` (the same key for the same settings; fields added since only when
    they are not their defaults)."""
    key = dict(section=rs.section, start=rs.start, batch=rs.batch, N=n_states,
               max_meshes=rs.max_meshes, discover_meshes=rs.discover_meshes,
               stop_after=list(rs.stop_after), n_keep=rs.n_keep, match_tol=rs.match_tol,
               chaos_steps=rs.chaos_steps, lyapunov_meshes=rs.lyapunov_meshes)
    if rs.attractor_cell != RunnerSettings().attractor_cell:
        key["attractor_cell"] = rs.attractor_cell
    return key


def tolerance_study(gears, grades, n_sets: int, points, *, torque=None, speed=None,
                    damping_ratio: float = 0.05, ics=None, desired="smooth",
                    thresholds: dict | None = None, seed: int = 0, section: str = "macro",
                    max_meshes: int = 3000, settings: RunnerSettings | None = None,
                    amplitude_meshes: int = 64, amplitude_samples: int = 32, rng_seed: int = 0,
                    progress: bool = False, client=None, directory=None, **legacy):
    """How the accuracy grade moves the dynamics: over ``n_sets`` manufactured gear sets
    per class, at every operating point, the attractors and the basin stability of the
    smooth motion.

    **Arguments:**
    - ``gears``: a `gj.GearGeometry` (with ``torque`` [N m] and ``speed`` [rad/s] of the
      pinion and ``damping_ratio``, as for `GearPair.from_geometry`) or a `gj.GearPair`
      made from one (its own deviations are replaced by each set's).
    - ``grades``: ISO 1328-1:2013 classes (1–11) and/or ``"perfect"`` (no deviations: the
      ideal pair, one set). ``n_sets``: sets per class; set j draws pinion and wheel by
      `gj.pitch.from_grade` with seeds 2(seed + j) and 2(seed + j) + 1.
    - ``points``: one operating point (a dict, e.g. ``{"omega_m": 1.7e4, "Fm": 300.0}``; SI
      names are set on the pair, others such as ``Omega`` on its nondimensional model) or a
      list of them.
    - ``ics``: the number of random states around the static deflection (default 256) or
      an array (B, 2), the same for every set and point; ``desired`` and ``thresholds``: as
      for `gj.assess_map` (the smooth motion by default; a set is *safe* at a point when
      the thresholds hold).
    - ``section``, ``max_meshes`` and ``settings`` (a `gj.RunnerSettings`; flat keywords
      for its other knobs still work, with a DeprecationWarning; its ``step_tol`` is not
      used: a gear pair has its own engine): as for `gj.basin_fractions`; ``client`` and
      ``directory`` as for `gj.operating_map` (sets run on Dask workers; finished sets kept
      for a resume).

    **Returns** an ``xarray.Dataset`` with dims (grade, set, point): ``r`` (grade, set);
    ``n_attractors``, ``smooth_only`` (the desired attractor is the only one and has macro
    period 1: N-1, or P-1 for the perfect pair), ``basin_stability``, ``safe``,
    ``desired_label``, ``worst_amplitude``, ``worst_impacts``; and over the sets (grade,
    point): ``p_smooth_only`` ± ``p_smooth_only_error`` (binomial), ``mean_basin_stability``
    ± ``mean_basin_stability_error`` (the standard error of the mean over sets),
    ``p_safe``, ``worst_set`` (the set of smallest basin stability) and
    ``worst_basin_stability``; ``r_median`` (grade). attrs: the tolerances of each class
    and ``runner_settings`` (the `gj.RunnerSettings` it ran with, as JSON).
    """
    import xarray as xr

    from .._core.geometry import pitch_tolerances

    rs = settings_from(settings, legacy, "tolerance_study", _LEGACY, section=section,
                       max_meshes=max_meshes)
    grades = _check_grades(grades)
    n_sets = _validate.count("n_sets", n_sets, 1)
    pts = _check_points(points)
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    seed = int(seed)
    pair, geometry = _base_pair(gears, torque, speed, damping_ratio)
    for g in grades:
        if g != PERFECT:
            pitch_tolerances(geometry, g, 0), pitch_tolerances(geometry, g, 1)  # in range
    sys0 = as_system(_at_point(pair, pts[0]))
    for p in pts[1:]:
        _at_point(pair, p)  # names checked before any work
    arr = initial_states(ics, sys0, default=256, rng_seed=rng_seed, finite=True)
    check_section(sys0, rs.section, "brute")
    th = _check_assess_of(sys0, desired, thresholds)  # the thresholds its capabilities allow
    cfg_kw: dict[str, Any] = dict(settings=rs, n_states=len(arr))
    resolve_settings(sys=sys0, **cfg_kw)  # checks the settings once
    meshes = _validate.count("amplitude_meshes", amplitude_meshes, 1)
    spm = _validate.count("amplitude_samples", amplitude_samples, 2)
    jobs = [(gi, j) for gi, g in enumerate(grades) for j in range(1 if g == PERFECT else n_sets)]
    store = None
    if directory is not None:
        key = {"grades": grades, "n_sets": n_sets, "points": pts, "seed": seed,
               "settings": _key_settings(rs, len(arr)),
               "cell": rs.cell, "meshes": meshes, "spm": spm,
               "ics": hashlib.sha256(np.ascontiguousarray(arr).tobytes()).hexdigest(),
               "pair": hashlib.sha256(describe(pair).encode()).hexdigest()}
        store = ChunkStore(directory, json.dumps(key, sort_keys=True), suffix=".json",
                           what="gear sets")
    if client is not None:
        from .._core.distributed import check_client

        check_client(client)
    bar = Progress(len(jobs), "tolerance study", progress)
    done, complete = {}, True
    try:
        todo = []
        for c, job in enumerate(jobs):
            got = None if store is None else store.read(c, lambda p: json.loads(p.read_text()))
            if got is None:
                todo.append(c)
            else:
                done[c] = (got["r"], got["points"])
                bar.step()
        args = (seed, pts, arr, cfg_kw, rs.cell, meshes, spm)
        items = [(pair, geometry, grades[jobs[c][0]], jobs[c][1]) for c in todo]
        if client is None:
            gen = ((c, _one_set(*it, *args)) for c, it in zip(todo, items))
        else:
            from .._core.distributed import as_completed_chunks

            gen = as_completed_chunks(client, _one_set, items, args, keys=todo)
        for c, res in gen:
            if store is not None:
                store.write(c, lambda tmp, res=res: tmp.write_text(
                    json.dumps({"r": res[0], "points": res[1]})))
            done[c] = res
            bar.step()
    except KeyboardInterrupt:
        complete = False
        warnings.warn(f"tolerance_study interrupted: returning the {len(done)} finished sets of "
                      f"{len(jobs)}", stacklevel=2)
        if not done:
            raise
    finally:
        bar.close()
    ds = _dataset(xr, pair, sys0, grades, n_sets, pts, jobs, done, arr, desired, th, geometry,
                  complete)
    ds.attrs["runner_settings"] = rs.to_json()
    return ds


def _desired(entries, desired, contact):
    ok = []
    for a, e in enumerate(entries):
        good = is_smooth(e, contact) if desired == "smooth" else bool(desired(dict(e)))
        if good:
            ok.append(a)
    return min(ok, key=lambda a: (entries[a]["amplitude"], a)) if ok else -1


def _dataset(xr, pair, sys0, grades, n_sets, pts, jobs, done, arr, desired, th, geometry,
             complete):
    from .._core.geometry import pitch_tolerances

    G, S, P = len(grades), n_sets, len(pts)
    r = np.full((G, S), -1, np.int64)
    shape = (G, S, P)
    n_att = np.full(shape, -1, np.int32)
    only = np.zeros(shape, bool)
    bs = np.full(shape, np.nan)
    safe = np.zeros(shape, bool)
    lab = np.full(shape, "", dtype=object)
    w_amp, w_imp = np.full(shape, np.nan), np.full(shape, np.nan)
    have = np.zeros((G, S), bool)
    contact = isinstance(sys0, AbstractClearances)
    for c, (rr, js) in done.items():
        gi, j = jobs[c]
        have[gi, j] = True
        r[gi, j] = rr
        for k, point in enumerate(json.loads(js)):
            ents = point["attractors"]
            n_att[gi, j, k] = len(ents)
            a = _desired(ents, desired, contact)
            b = ents[a]["fraction"] if a >= 0 else 0.0
            bs[gi, j, k] = b
            lab[gi, j, k] = ents[a]["label"] if a >= 0 else ""
            only[gi, j, k] = a >= 0 and len(ents) == 1 and ents[a]["macro_period"] == 1
            if ents:
                w_amp[gi, j, k] = max(e["amplitude"] for e in ents)
                w_imp[gi, j, k] = max(e["impacts"] for e in ents) if contact else np.nan
            ok = a >= 0 and b >= th.get("basin_stability", 0.0)
            if a >= 0 and "amplitude" in th:
                ok &= ents[a]["amplitude"] <= th["amplitude"]
            if a >= 0 and "impacts" in th:
                ok &= ents[a]["impacts"] <= th["impacts"]
            if "worst_amplitude" in th:
                ok &= bool(w_amp[gi, j, k] <= th["worst_amplitude"])
            if "worst_impacts" in th:
                ok &= bool(w_imp[gi, j, k] <= th["worst_impacts"])
            safe[gi, j, k] = ok
    n = have.sum(1)[:, None]  # sets finished per grade
    h3 = have[..., None]
    with np.errstate(invalid="ignore", divide="ignore"):
        p_only = np.where(h3, only, 0).sum(1) / n
        p_safe = np.where(h3, safe, 0).sum(1) / n
        mean_bs = np.nansum(np.where(h3, bs, np.nan), 1) / n
        sd = np.sqrt(np.nansum(np.where(h3, (bs - mean_bs[:, None]) ** 2, np.nan), 1)
                     / np.maximum(n - 1, 1))
        mean_err = np.where(n > 1, sd / np.sqrt(n), np.nan)
        p_err = np.sqrt(p_only * (1 - p_only) / n)
    worst, worst_bs = np.full((G, P), -1, np.int32), np.full((G, P), np.nan)
    for gi in range(G):
        for k in range(P):
            js = np.flatnonzero(have[gi])
            if len(js):
                w = js[np.argmin(bs[gi, js, k])]
                worst[gi, k], worst_bs[gi, k] = w, bs[gi, w, k]
    r_med = np.array([np.median(r[gi][have[gi]]) if have[gi].any() else np.nan for gi in range(G)])
    tol = {str(g): ({"f_pT": [pitch_tolerances(geometry, g, i)["f_pT"] for i in (0, 1)],
                     "F_pT": [pitch_tolerances(geometry, g, i)["F_pT"] for i in (0, 1)]}
                    if g != "perfect" else None) for g in grades}
    dims = ("grade", "set", "point")
    ds = xr.Dataset(
        {"r": (("grade", "set"), r), "finished": (("grade", "set"), have),
         "n_attractors": (dims, n_att), "smooth_only": (dims, only),
         "basin_stability": (dims, bs), "safe": (dims, safe),
         "desired_label": (dims, lab.astype(str)), "worst_amplitude": (dims, w_amp),
         "worst_impacts": (dims, w_imp), "p_smooth_only": (("grade", "point"), p_only),
         "p_smooth_only_error": (("grade", "point"), p_err),
         "mean_basin_stability": (("grade", "point"), mean_bs),
         "mean_basin_stability_error": (("grade", "point"), mean_err),
         "p_safe": (("grade", "point"), p_safe), "worst_set": (("grade", "point"), worst),
         "worst_basin_stability": (("grade", "point"), worst_bs), "r_median": (("grade",), r_med)},
        coords={"grade": [str(g) for g in grades], "set": np.arange(S), "point": np.arange(P)})
    ds.attrs.update(result_attrs(
        "tolerance_study", pair, prepared=sys0, complete=complete, n_ics=int(len(arr)),
        points=json.dumps(pts), tolerances=json.dumps(tol), thresholds=json.dumps(th),
        desired_rule=(desired if isinstance(desired, str)
                      else getattr(desired, "__name__", "callable")),
        note="the 'perfect' grade is one set (no deviations); its set index 0 only"))
    return ds
