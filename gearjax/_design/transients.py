"""Shocks: how hard a kick tips an attractor over (the minimal fatal shock) and how fast the
pair recovers from a kick it survives (MODEL.md §7).

A shock is a perturbation added to the state at the start of a mesh of the attractor's orbit;
every mesh phase of its period on Σ_μ is a separate case. The fate of a shocked state comes
from the basins' runner (the early-stopping brute force, with the catalogue the attractor
was found in, so "the same attractor" means the same catalogue entry): a shocked state at
mesh phase k is first carried by the engine to the end of the orbit's period (a multiple of
r), where every case starts in phase, and all cases run in one batch.
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from typing import Any

import numpy as np

from .._analyses.basins import DIVERGED_FATE, UNRESOLVED_FATE, Catalogue, Runner, box_grid
from .._analyses.basins.runner import ResolvedSettings, resolve_settings
from .._analyses.basins.settings import RunnerSettings, settings_from
from .._analyses.common import check_step_tol, describe, result_attrs
from .._core import validate as _validate
from .._systems.base import as_system
from .._systems.capabilities import AbstractMeshing, require
from .._systems.forced import auto_fixed_step

__all__ = ["shock_robustness", "recovery_time"]


def _attractor(system, attractor, which, solver=None):
    """(prepared system, settings, catalogue, index of the attractor) from a result of
    `gj.basins` / `gj.basin_fractions` that found it, after checking that the result is of
    this system and that ``which`` names one of its attractors."""
    attrs = getattr(attractor, "attrs", None)
    if attrs is None or "catalogue" not in attrs or "settings" not in attrs:
        raise ValueError("attractor must be a result of gj.basins or gj.basin_fractions (an "
                         "xarray.Dataset with its catalogue); got "
                         f"{type(attractor).__name__}")
    if attrs.get("system") != describe(system):
        raise ValueError("attractor: that result was computed for another system or other "
                         "parameter values than this one; compute it for this system "
                         "(gj.basin_fractions(system, ics))")
    cat = Catalogue.from_json(attrs["catalogue"])
    labels = [e["label"] for e in cat.items]
    if isinstance(which, str):
        hits = [a for a, lab in enumerate(labels) if lab == which]
        if len(hits) != 1:
            raise ValueError(f"which = {which!r}: {'no' if not hits else len(hits)} attractor(s) "
                             f"with that label in the catalogue {labels}; give the index")
        which = hits[0]
    if isinstance(which, bool) or not isinstance(which, (int, np.integer)) \
            or not 0 <= int(which) < len(labels):
        raise ValueError(f"which must be an attractor index 0..{len(labels) - 1} or a label of "
                         f"the catalogue {labels}, got {which!r}")
    a = int(which)
    if not cat.items[a]["periodic"]:
        raise ValueError(f"attractor {a} ({labels[a]}) is not periodic: shocks are defined from "
                         "the points of a periodic orbit (MODEL.md §7)")
    names = {f.name for f in dataclasses.fields(ResolvedSettings)}
    recorded: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v)
                                for k, v in json.loads(attrs["settings"]).items() if k in names}
    cfg = ResolvedSettings(**recorded)
    return as_system(system, solver), cfg, cat, a


def _with_settings(fn, sys, saved, settings, rs):
    """The runner's settings of the shocks: those the attractor was found with (``saved``)
    when ``settings`` is None, else ``settings`` resolved (on the attractor's section and
    start, which its catalogue's points belong to; its batch where settings leave it
    None)."""
    if settings is None:
        return saved
    for k in ("section", "start"):
        if getattr(rs, k) != getattr(saved, k):
            raise ValueError(f"{fn}: settings.{k} = {getattr(rs, k)!r}, but the attractor was "
                             f"found with {k} = {getattr(saved, k)!r} (its catalogue's points "
                             f"belong to it); allowed: {k}={getattr(saved, k)!r}")
    return resolve_settings(rs if rs.batch is not None else rs.replace(batch=saved.batch),
                            sys, 0)


def _public(sys, cfg, rs):
    """The `gj.RunnerSettings` a shock study ran with: the runner's ``cfg`` (resolving it
    again gives ``cfg``), with the ``cell`` and ``step_tol`` of ``rs``."""
    step = sys.section_step(cfg.section)
    return RunnerSettings(
        section=cfg.section, start=cfg.start, batch=cfg.batch, max_meshes=cfg.max_steps * step,
        discover_meshes=cfg.discover_steps * step, stop_after=tuple(cfg.stop_after),
        n_keep=cfg.n_keep, match_tol=cfg.match_tol, chaos_steps=cfg.chaos_steps,
        lyapunov_meshes=cfg.lyapunov_meshes, attractor_cell=cfg.attractor_cell, cell=rs.cell,
        step_tol=rs.step_tol).to_json()


def _orbit(sys, entry, start):
    """The orbit's states at the start of each mesh of one period (p, d), from its first
    Σ_M point at mesh ``start``, and p."""
    p = int(entry["micro_period"])
    y0 = np.atleast_2d(np.asarray(entry["macro"], float))[:1]
    pts, st = sys.section_points(y0, start, p, 1)
    return np.asarray(pts)[0], p


def _torque(system, d):
    """The unit direction (d,) of a torque impulse (MODEL.md §7: it changes the velocity
    only): the system's `gj.AbstractMeshing.torque_direction` (x̄' of a gear pair); for a
    system without that capability the second component of a 2-d (position, velocity)
    state; any other system is refused with a TypeError naming the capability."""
    if isinstance(system, AbstractMeshing):
        return np.asarray(system.torque_direction, dtype=float).reshape(d)
    if system is not None and d not in (2, None):
        require(system, AbstractMeshing, f"directions='torque' (a {d}-d state: which "
                                         "component a torque impulse changes)")
    e = np.zeros(d)
    e[1] = 1.0
    return e


def _check_torque(system, directions):
    """Refuses ``directions='torque'`` for a system that cannot say what it means, before
    anything is computed."""
    if isinstance(directions, str) and directions == "torque":
        sys = as_system(system)
        if not isinstance(sys, AbstractMeshing) and sys.dim not in (2, None):
            _torque(sys, sys.dim)


def _directions(kind, d, n, system=None):
    """Unit direction vectors (m, d) and their names."""
    if isinstance(kind, str):
        if kind == "torque":  # a torque impulse changes the velocity only (MODEL.md §7)
            e = _torque(system, d)
            return np.stack([e, -e]) + 0.0, ["+v", "-v"]  # (+ 0.0: no −0 components)
        if kind == "all":
            if d != 2:
                raise ValueError(f"directions='all' covers the state plane of a 2-d system; this "
                                 f"one has d = {d}: give the directions as an array (m, {d})")
            th = 2 * np.pi * np.arange(n) / n
            return np.stack([np.cos(th), np.sin(th)], 1), [f"{np.degrees(t):.1f} deg" for t in th]
        raise ValueError(f"directions must be 'torque', 'all' or an array (m, {d}), got {kind!r}")
    e = np.asarray(kind, dtype=float)
    if e.ndim != 2 or e.shape[1] != d or len(e) == 0:
        raise ValueError(f"directions must have shape (m, {d}) (the state dimension {d}), got "
                         f"shape {e.shape}")
    norm = np.linalg.norm(e, axis=1)
    if not np.all(np.isfinite(e)) or np.any(norm == 0):
        raise ValueError("directions must be finite and non-zero")
    return e / norm[:, None], [f"d{i}" for i in range(len(e))]


class _Fates:
    """Fates of shocked states (phase index, state) through one runner: its records sized
    for ``capacity`` states, so every call of at most that many runs the same compiled
    program. A state at mesh phase k is first carried (−k) mod r meshes, to the phase at
    which the runner's trajectories enter, by that same program (`Runner.map_states`); for
    r = 1 nothing is carried."""

    def __init__(self, sys, cfg, cat, cell, box, capacity):
        self.start, self.capacity = cfg.start, int(capacity)
        self.runner = Runner(sys, box_grid(sys, cfg, cell, box), cfg,
                             Catalogue.from_json(cat.to_json()), capacity=self.capacity)
        self.states = self.calls = 0  # shocked states run, runner batches

    def __call__(self, phase, y):
        y = np.array(y, float)
        phase = np.asarray(phase)
        r = self.runner.r
        for k in np.unique(phase):
            n = (-int(k)) % r
            if n:
                sel = phase == k
                y[sel] = self.runner.map_states(y[sel], self.start + int(k), n)[0]
        ok = np.nonzero(np.all(np.isfinite(y), axis=1))[0]
        fate = np.full(len(y), DIVERGED_FATE, np.int64)
        for a in range(0, len(ok), self.capacity):  # more than the capacity: in parts
            part = ok[a:a + self.capacity]
            fate[part] = np.asarray(self.runner.run(y[part])[0])
            self.calls += 1
        self.states += len(y)
        return fate

    @property
    def items(self):
        return self.runner.cat.items


def _scan(fates, orbit, ph, E, a, h, J, R):
    """The first scan point j·h (j = 1 … J) along every line (phase ``ph[i]`` from the
    orbit's state there, direction ``E[m]``) whose fate is not ``a``: (j (P, M), 0 where
    none; its fate, ``a`` where none; rounds). The live lines advance together, each by
    its next R // (live lines) points a round (one runner batch of at most R states): a
    line stops at its first change, so a line's work is its points up to it."""
    P, M = len(ph), len(E)
    first = np.zeros((P, M), np.int64)
    dest = np.full((P, M), a, np.int64)
    live = np.ones((P, M), bool)
    j0 = rounds = 0
    while live.any() and j0 < J:
        pi, mi = np.nonzero(live)
        j = np.arange(j0 + 1, min(J, j0 + max(1, R // len(pi))) + 1)
        Y = orbit[ph[pi]][:, None, :] + (j * h)[None, :, None] * E[mi][:, None, :]
        F = fates(np.repeat(ph[pi], len(j)), Y.reshape(-1, orbit.shape[1])).reshape(len(pi), -1)
        changed = F != a
        hit = changed.any(1)
        k = np.argmax(changed, 1)[hit]
        first[pi[hit], mi[hit]] = j[k]
        dest[pi[hit], mi[hit]] = F[hit, k]
        live[pi[hit], mi[hit]] = False
        j0, rounds = int(j[-1]), rounds + 1
    return first, dest, rounds


def _refine(fates, orbit, ph, E, a, lo, hi, dest, tol, R):
    """The brackets (lo, hi] (lo keeps the attractor, hi does not; NaN hi: no bracket)
    narrowed to ``tol`` by K-section, all lines together: each round evaluates K − 1
    evenly spaced interior points of every open bracket (K up to R // (open brackets), one
    runner batch of at most R states, so every round runs the one compiled program) and
    keeps the sub-interval before the first interior point with another fate — the first
    change inside the bracket, not some change. Returns (lo, hi, dest, rounds)."""
    lo, hi, dest = lo.copy(), hi.copy(), dest.copy()
    rounds = 0
    while True:
        todo = np.isfinite(hi) & (hi - lo > tol)
        if not todo.any():
            return lo, hi, dest, rounds
        pi, mi = np.nonzero(todo)
        L, H = lo[pi, mi], hi[pi, mi]
        K = int(min(max(2, R // len(pi)), math.ceil(np.max(H - L) / tol)))
        s = L[:, None] + (H - L)[:, None] * (np.arange(1, K) / K)[None]
        Y = orbit[ph[pi]][:, None, :] + s[..., None] * E[mi][:, None, :]
        F = fates(np.repeat(ph[pi], K - 1), Y.reshape(-1, orbit.shape[1])).reshape(len(pi), -1)
        changed = F != a
        hit = changed.any(1)
        k = np.argmax(changed, 1)
        row = np.arange(len(pi))
        hi[pi, mi] = np.where(hit, s[row, k], H)
        lo[pi, mi] = np.where(hit, np.where(k > 0, s[row, np.maximum(k - 1, 0)], L), s[:, -1])
        dest[pi[hit], mi[hit]] = F[hit, k[hit]]
        rounds += 1


#: resolution of the scan by default (state units)
RESOLUTION = 1e-3


def _scan_step(resolution, n_scan, max_shock):
    """The scan's step (state units) from ``resolution`` or the deprecated ``n_scan``."""
    if n_scan is not None:
        if resolution is not None:
            raise ValueError("give resolution= (the scan's step, state units) or the deprecated "
                             f"n_scan=, not both; got resolution={resolution!r}, n_scan={n_scan!r}")
        n_scan = _validate.count("n_scan", n_scan, 1)
        warnings.warn("shock_robustness: n_scan is deprecated: the scan's step is resolution= "
                      f"(state units, default {RESOLUTION:g}), which does not change with "
                      f"max_shock; n_scan={n_scan} is read as resolution = max_shock / n_scan "
                      f"= {max_shock / n_scan:.6g}", DeprecationWarning, stacklevel=3)
        return max_shock / n_scan
    h = _validate.positive("resolution", RESOLUTION if resolution is None else resolution,
                           "state units")
    if h > max_shock:
        raise ValueError(f"resolution must be <= max_shock = {max_shock:g} (the scan's step, "
                         f"state units), got {h!r}")
    return h


def _round_size(lines):
    """(states per runner batch, which is the runner's capacity; its working set): 16384
    and 1024 for up to 64 lines, else 65536 and 4096. They depend on the number of lines
    only, in two classes: the torque lines and 64 directions of one system run one
    compiled program, and a larger max_shock or a finer resolution runs the same."""
    return (16384, 1024) if lines <= 64 else (65536, 4096)


def shock_robustness(system, attractor, which=0, *, directions="torque", n_directions: int = 64,
                     max_shock: float = 4.0, resolution: float | None = None, tol: float = 1e-4,
                     phases=None, step_tol: float | None = 1e-9,
                     settings: RunnerSettings | None = None, solver=None,
                     n_scan: int | None = None, **legacy):
    """The smallest shock that tips an attractor over, for every mesh phase of its orbit and
    every direction asked for.

    **Arguments:**
    - ``system`` and ``attractor``: the system and a result of `gj.basin_fractions` or
      `gj.basins` computed for it (its catalogue; ``which``: the attractor's index or its
      label). The shocks' fates come from the same runner and settings, so "another
      attractor" means another entry of that catalogue (or a new one found from a shock).
    - ``directions``: ``"torque"`` (MODEL.md §7: a torque impulse changes x̄' only: the two
      directions ±x̄'; the system's `gj.AbstractMeshing.torque_direction`, for a 2-d
      system without that capability its second component, the velocity; any other
      system is refused with a TypeError naming the capability), ``"all"``
      (``n_directions`` directions evenly around the state plane of a 2-d system, the
      Euclidean norm in (x̄, x̄')), or an array (m, d) of directions (normalised: any
      system).
    - ``max_shock``: the largest shock tried (state units).
    - ``resolution``: the scan's step (state units, default 1e-3): the shocks
      ``resolution · j`` (j = 1, 2, … up to max_shock) are tried along each line until the
      first that does not keep the attractor — basins interleave, and a band of another
      fate narrower than the step may be stepped over, one wider may not — then that
      bracket is narrowed to ``tol`` (the sub-interval before the first change inside it,
      each round). The step is absolute, so the answer does not change when max_shock grows.
    - ``n_scan``: deprecated (a DeprecationWarning): read as resolution = max_shock / n_scan.
    - ``phases``: the mesh phases of the orbit's period to shock (default: all of them).
    - ``settings``: a `gj.RunnerSettings`: None (default) runs the shocks with the
      runner's settings the attractor was found with and ``cell`` 0.02; given, its fields
      are used (its section and start must be the attractor's). ``cell=`` as a flat
      keyword still works, with a DeprecationWarning.
    - ``step_tol`` (or ``settings.step_tol``): for a smooth `gj.ForcedSystem` without
      ``steps_per_period``, the automatic fixed step chosen on the shocked states (as in
      `gj.basin_fractions`).

    The work: every line's scan points up to its first change, in runner batches of up to
    16384 states (65536 beyond 64 lines) (all lines together, one compiled program for the
    scan and every narrowing round); a state on the attractor's side stops as soon as it reaches the
    attractor's cells of the catalogue, so the meshes go to the states near a boundary.

    **Returns:** an ``xarray.Dataset`` over (phase, direction): ``shock`` (the smallest fatal
    shock size, to ``tol`` above the first change of fate found at the scan's resolution,
    NaN if none up to ``max_shock``), ``shock_below`` (the bracket's lower end: the largest
    size tried below it that keeps the attractor, at most ``tol`` below), ``destination``
    (where the state goes then: an attractor index of ``attrs["catalogue"]``, −1 diverged,
    −2 unresolved, −3 no fatal shock) and ``destination_label``; the orbit's ``state`` at
    each phase and the ``direction`` vectors; attrs ``resolution``, ``tol``, ``max_shock``,
    ``mfs`` (the minimal fatal shock over all, as Attractors.jl defines it), ``mfs_phase``,
    ``mfs_direction`` (the vector), ``mfs_destination``, ``attractor`` (the index), its
    ``label``, the states run (``shocked_states``), the rounds and the ``integrator``.
    """
    import time

    t0 = time.perf_counter()
    rs = settings_from(settings, legacy, "shock_robustness", ("cell",), step_tol=step_tol)
    _check_torque(system, directions)
    sys, cfg, cat, a = _attractor(system, attractor, which, solver)
    cfg = _with_settings("shock_robustness", sys, cfg, settings, rs)
    cell, step_tol = rs.cell, rs.step_tol
    entry = cat.items[a]
    d = np.atleast_2d(np.asarray(entry["macro"], float)).shape[1]
    E, names = _directions(directions, d, _validate.count("n_directions", n_directions, 1), sys)
    max_shock = _validate.positive("max_shock", max_shock, "state units")
    h = _scan_step(resolution, n_scan, max_shock)
    tol = _validate.positive("tol", tol, "state units")
    sys, integrator = _integrator(sys, entry, E, h, max_shock, step_tol)
    orbit, p = _orbit(sys, entry, cfg.start)
    ph = _check_phases(phases, p)
    R, W = _round_size(len(ph) * len(E))
    box = np.concatenate([orbit] + [np.asarray(e["reg_points"], float).reshape(-1, d)
                                    for e in cat.items])
    cfg = dataclasses.replace(cfg, batch=W)
    fates = _Fates(sys, cfg, cat, float(cell), box, capacity=R)
    J = int(math.ceil(max_shock / h * (1 - 1e-12)))
    first, dest, n_scan_rounds = _scan(fates, orbit, ph, E, a, h, J, R)
    found = first > 0
    lo = np.where(found, (first - 1) * h, 0.0)
    hi = np.where(found, first * h, np.nan)
    lo, hi, dest, n_refine = _refine(fates, orbit, ph, E, a, lo, hi, dest, tol, R)
    live = np.isfinite(hi) & (hi <= max_shock)
    info = dict(resolution=float(h), tol=float(tol), max_shock=float(max_shock),
                shocked_states=int(fates.states), runner_batches=int(fates.calls),
                scan_rounds=int(n_scan_rounds), refine_rounds=int(n_refine),
                batch_states=int(R), working_set=int(W), integrator=integrator or "",
                runner_settings=_public(sys, cfg, rs),
                wall_time_s=time.perf_counter() - t0)
    return _shock_dataset(system, sys, entry, a, ph, E, names, orbit,
                          (np.where(live, hi, np.nan), np.where(live, lo, np.nan)), dest, live,
                          fates, directions, p, info)


def _integrator(sys, entry, E, h, max_shock, step_tol):
    """The prepared system and the note of its integrator: the automatic fixed step of a
    smooth `gj.ForcedSystem`, chosen on the attractor's points shocked along every
    direction (sizes h … max_shock), as `gj.basin_fractions` chooses it on its states."""
    base = np.atleast_2d(np.asarray(entry["macro"], float))
    sizes = np.unique([h, max_shock / 4, max_shock / 2, max_shock])
    y = base[:, None, None, :] + sizes[None, :, None, None] * E[None, None, :, :]
    states = np.concatenate([base, y.reshape(-1, base.shape[1])])
    return auto_fixed_step(sys, states, check_step_tol(step_tol))


def _check_phases(phases, p):
    ph = np.arange(p) if phases is None else np.asarray(phases, dtype=int).reshape(-1)
    if ph.size == 0 or np.any(ph < 0) or np.any(ph >= p):
        raise ValueError(f"phases must be mesh phases 0..{p - 1} of the orbit's period p = {p}, "
                         f"got {phases!r}")
    return ph


def _labels(items, dest):
    return np.array([items[int(x)]["label"] if x >= 0 else ("diverged" if x == DIVERGED_FATE else
                     "unresolved") for x in np.ravel(dest)], dtype=object).reshape(np.shape(dest))


def _shock_dataset(system, sys, entry, a, ph, E, names, orbit, shock, dest, live, fates,
                   directions, p, info):
    """The dataset of `shock_robustness` and its MFS attrs; ``shock``: (the bracket's upper
    end, its lower end)."""
    import xarray as xr

    shock, below = shock
    lab = np.where(live, _labels(fates.items, dest), "")
    dest = np.where(live, dest, UNRESOLVED_FATE - 1)  # -3: no fatal shock up to max_shock
    if np.any(live):
        k = np.nanargmin(np.where(live, shock, np.inf))
        i, j = np.unravel_index(k, shock.shape)
        mfs = dict(mfs=float(shock[i, j]), mfs_phase=int(ph[i]), mfs_direction=E[j].tolist(),
                   mfs_destination=int(dest[i, j]), mfs_destination_label=str(lab[i, j]))
    else:
        mfs = dict(mfs=math.nan, mfs_phase=-1, mfs_direction=[], mfs_destination=-3,
                   mfs_destination_label="")
    ds = xr.Dataset(
        {"shock": (("phase", "direction"), shock), "shock_below": (("phase", "direction"), below),
         "destination": (("phase", "direction"), dest.astype(np.int32)),
         "destination_label": (("phase", "direction"), lab.astype(str)),
         "state": (("phase", "dim"), orbit[ph]), "direction_vector": (("direction", "dim"), E)},
        coords={"phase": ph, "direction": names, "dim": list(sys.state_names)})
    mfs_attrs: dict[str, Any] = {k: (json.dumps(v) if isinstance(v, list) else v)
                                 for k, v in mfs.items()}
    ds.attrs.update(result_attrs(
        "shock_robustness", system, prepared=sys, attractor=a, label=entry["label"],
        micro_period=p, directions=directions if isinstance(directions, str) else "array",
        catalogue=fates.runner.cat.to_json(), **info, **mfs_attrs,
        note="destination -3: no fatal shock up to max_shock along that line; shock: the first "
             "change of fate found at the scan's resolution, narrowed to tol"))
    return ds


def recovery_time(system, attractor, shocks, which=0, *, directions="torque",
                  n_directions: int = 64, eps: float = 0.01, max_meshes: int = 2000,
                  phases=None, settings: RunnerSettings | None = None, solver=None, **legacy):
    """How long the pair takes to come back to an attractor after a shock it survives.

    For every mesh phase of the attractor's orbit (``phases``, default all), every direction
    (as in `shock_robustness`: ``"torque"`` needs `gj.AbstractMeshing` beyond a 2-d state,
    an array (m, d) works for any system) and every size in ``shocks``, the shocked state
    is followed
    mesh by mesh: its recovery time is the first mesh after the shock at which its distance
    to the orbit's state of the same phase is below ``eps`` (state units), within
    ``max_meshes``. A state that does not come back gets the attractor it ends on instead
    (from the runner, as in `shock_robustness`, with its ``settings``: a
    `gj.RunnerSettings`, None for the attractor's; ``cell=`` as a flat keyword still works,
    with a DeprecationWarning). ``max_meshes`` here is the recovery window, not the
    runner's (``settings.max_meshes``).

    **Returns:** an ``xarray.Dataset`` over (shock, phase, direction): ``meshes`` (the
    recovery time in meshes, −1 if not within ``max_meshes``), ``time`` (in the system's
    time unit: meshes × its step period), ``recovered``, ``destination`` (the attractor's
    index when recovered, else where the state goes) and ``destination_label``; over
    (shock,) the median and largest recovery time over the phases and directions."""
    import xarray as xr

    rs = settings_from(settings, legacy, "recovery_time", ("cell",))
    _check_torque(system, directions)
    sys, cfg, cat, a = _attractor(system, attractor, which, solver)
    cfg = _with_settings("recovery_time", sys, cfg, settings, rs)
    cell = rs.cell
    entry = cat.items[a]
    orbit, p = _orbit(sys, entry, cfg.start)
    d = orbit.shape[1]
    E, names = _directions(directions, d, _validate.count("n_directions", n_directions, 1), sys)
    sz = np.asarray(shocks, dtype=float).reshape(-1)
    if sz.size == 0 or not np.all(np.isfinite(sz)) or np.any(sz < 0):
        raise ValueError(f"shocks must be shock sizes >= 0 (state units), got {shocks!r}")
    eps = _validate.positive("eps", eps, "state units")
    max_meshes = _validate.count("max_meshes", max_meshes, 1)
    ph = np.arange(p) if phases is None else np.asarray(phases, dtype=int).reshape(-1)
    if ph.size == 0 or np.any(ph < 0) or np.any(ph >= p):
        raise ValueError(f"phases must be mesh phases 0..{p - 1} of the orbit's period p = {p}, "
                         f"got {phases!r}")
    S, P, M = len(sz), len(ph), len(E)
    Y = orbit[ph][None, :, None, :] + sz[:, None, None, None] * E[None, None, :, :]
    meshes = np.full((S, P, M), -1, np.int64)
    for i, k in enumerate(ph):  # one phase at a time: the states share their start mesh
        y = Y[:, i].reshape(-1, d)
        pts, st = sys.section_points(y, cfg.start + int(k), max_meshes + 1, 1)
        pts = np.asarray(pts)  # (B, max_meshes + 1, d): the state at the start of each mesh
        ref = orbit[(int(k) + np.arange(max_meshes + 1)) % p]
        dist = np.linalg.norm(pts - ref[None], axis=-1)
        inside = np.where(np.isfinite(dist), dist < eps, False)
        got = inside.any(1)
        meshes[:, i] = np.where(got, np.argmax(inside, 1), -1).reshape(S, M)
    recovered = meshes >= 0
    dest = np.full((S, P, M), a, np.int64)
    if (~recovered).any():
        fates = _Fates(sys, cfg, cat, float(cell), np.concatenate([Y.reshape(-1, d), orbit]),
                       capacity=int((~recovered).sum()))
        si, pi, mi = np.nonzero(~recovered)
        dest[si, pi, mi] = fates(ph[pi], Y[si, pi, mi])
        items = fates.items
    else:
        items = cat.items
    lab = np.array([items[int(x)]["label"] if x >= 0 else ("diverged" if x == DIVERGED_FATE
                    else "unresolved") for x in dest.ravel()]).reshape(S, P, M)
    T = float(np.asarray(sys.step_time))
    time = np.where(recovered, meshes * T, np.nan)
    with np.errstate(invalid="ignore"):
        med = np.array([np.nanmedian(np.where(recovered[s], meshes[s], np.nan))
                        if recovered[s].any() else np.nan for s in range(S)])
        worst = np.array([meshes[s][recovered[s]].max() if recovered[s].any() else -1
                          for s in range(S)])
    dims = ("shock", "phase", "direction")
    ds = xr.Dataset(
        {"meshes": (dims, meshes.astype(np.int32)), "time": (dims, time),
         "recovered": (dims, recovered), "destination": (dims, dest.astype(np.int32)),
         "destination_label": (dims, lab.astype(str)),
         "median_meshes": (("shock",), med), "max_meshes": (("shock",), worst.astype(np.int32)),
         "state": (("phase", "dim"), orbit[ph]), "direction_vector": (("direction", "dim"), E)},
        coords={"shock": sz, "phase": ph, "direction": names, "dim": list(sys.state_names)})
    ds.attrs.update(result_attrs("recovery_time", system, prepared=sys, attractor=a,
                                 label=entry["label"], eps=float(eps), max_meshes_tried=max_meshes,
                                 runner_settings=_public(sys, cfg, rs),
                                 time_unit=sys.time_unit))
    return ds
