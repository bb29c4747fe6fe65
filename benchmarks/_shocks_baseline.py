"""The baseline of benchmarks/shocks.py: `gj.shock_robustness` as it was before issue 34
(gearjax/_design/transients.py at 6e7611a), kept verbatim but for its imports (absolute; the
helpers issue 34 left unchanged, `_attractor`, `_orbit`, `_directions`, come from the package) and
without `recovery_time`: a scan of ``n_scan`` points up to ``max_shock`` (its step
max_shock / n_scan), then a bisection of the first bracket, each phase carried by
`block_stats` per call, on the system as given (no automatic fixed step).

The old module's docstring:

Shocks: how hard a kick tips an attractor over (the minimal fatal shock) and how fast the
pair recovers from a kick it survives (MODEL.md §7).

A shock is a perturbation added to the state at the start of a mesh of the attractor's orbit;
every mesh phase of its period on Σ_μ is a separate case. The fate of a shocked state comes
from the basins' runner (the early-stopping brute force, with the catalogue the attractor
was found in, so "the same attractor" means the same catalogue entry): a shocked state at
mesh phase k is first carried by the engine to the end of the orbit's period (a multiple of
r), where every case starts in phase, and all cases run in one batch.
"""

from __future__ import annotations

import json
import math

import numpy as np

from gearjax._analyses.basins import DIVERGED_FATE, UNRESOLVED_FATE, Catalogue, Runner, box_grid
from gearjax._analyses.common import result_attrs
from gearjax._core import validate as _validate

# unchanged by issue 34: the baseline shares them with the package
from gearjax._design.transients import _attractor, _directions, _orbit

__all__ = ["shock_robustness"]


class _Fates:
    """Fates of shocked states (phase index, state) through one runner (one compiled
    program for every call): each state is carried to the end of the orbit's period first."""

    def __init__(self, sys, cfg, cat, cell, box, capacity, start, p):
        self.sys, self.start, self.p = sys, start, p
        self.runner = Runner(sys, box_grid(sys, cfg, cell, box), cfg,
                             Catalogue.from_json(cat.to_json()), capacity=capacity)

    def __call__(self, phase, y):
        y = np.asarray(y, float)
        out = np.empty_like(y)
        for k in np.unique(phase):
            sel = phase == k
            n = self.p - int(k)
            if n:
                out[sel] = np.asarray(self.sys.block(y[sel], self.start + int(k), n)[0])
            else:
                out[sel] = y[sel]
        ok = np.all(np.isfinite(out), axis=1)
        fate = np.full(len(y), DIVERGED_FATE, np.int64)
        if ok.any():
            f, _ = self.runner.run(out[ok])
            fate[ok] = np.asarray(f)
        return fate

    @property
    def items(self):
        return self.runner.cat.items


def shock_robustness(system, attractor, which=0, *, directions="torque", n_directions: int = 64,
                     max_shock: float = 4.0, n_scan: int = 32, tol: float = 1e-4,
                     phases=None, cell: float = 0.02, solver=None):
    """The smallest shock that tips an attractor over, for every mesh phase of its orbit and
    every direction asked for.

    **Arguments:**
    - ``system`` and ``attractor``: the system and a result of `gj.basin_fractions` or
      `gj.basins` computed for it (its catalogue; ``which``: the attractor's index or its
      label). The shocks' fates come from the same runner and settings, so "another
      attractor" means another entry of that catalogue (or a new one found from a shock).
    - ``directions``: ``"torque"`` (MODEL.md §7: a torque impulse changes x̄' only: the two
      directions ±x̄'), ``"all"`` (``n_directions`` directions evenly around the state plane,
      the Euclidean norm in (x̄, x̄')), or an array (m, d) of directions (normalised).
    - ``max_shock``: the largest shock tried (state units); ``n_scan``: the shocks
      ``max_shock · j / n_scan`` tried along each line first — the *first* change of fate
      along it is bracketed by the scan (basins interleave: a bisection alone finds some
      crossing, not the first), then bisected to ``tol``.
    - ``phases``: the mesh phases of the orbit's period to shock (default: all of them).

    **Returns:** an ``xarray.Dataset`` over (phase, direction): ``shock`` (the smallest fatal
    shock size, NaN if none up to ``max_shock``), ``destination`` (where the state goes
    then: an attractor index of ``attrs["catalogue"]``, −1 diverged, −2 unresolved) and
    ``destination_label``; the orbit's ``state`` at each phase and the ``direction``
    vectors; attrs ``mfs`` (the minimal fatal shock over all, as Attractors.jl defines
    it), ``mfs_phase``, ``mfs_direction`` (the vector), ``mfs_destination``, ``attractor``
    (the index) and its ``label``.
    """
    import xarray as xr

    sys, cfg, cat, a = _attractor(system, attractor, which, solver)
    entry = cat.items[a]
    orbit, p = _orbit(sys, entry, cfg.start)
    d = orbit.shape[1]
    n_directions = _validate.count("n_directions", n_directions, 1)
    E, names = _directions(directions, d, n_directions)
    max_shock = _validate.positive("max_shock", max_shock, "state units")
    n_scan = _validate.count("n_scan", n_scan, 1)
    tol = _validate.positive("tol", tol, "state units")
    ph = np.arange(p) if phases is None else np.asarray(phases, dtype=int).reshape(-1)
    if ph.size == 0 or np.any(ph < 0) or np.any(ph >= p):
        raise ValueError(f"phases must be mesh phases 0..{p - 1} of the orbit's period p = {p}, "
                         f"got {phases!r}")
    P, M = len(ph), len(E)
    s = max_shock * np.arange(1, n_scan + 1) / n_scan
    # every (phase, direction, scan size) at once
    Y = orbit[ph][:, None, None, :] + s[None, None, :, None] * E[None, :, None, :]
    phase = np.broadcast_to(ph[:, None, None], (P, M, n_scan)).reshape(-1)
    fates = _Fates(sys, cfg, cat, float(cell), np.concatenate([Y.reshape(-1, d), orbit]),
                   capacity=P * M * n_scan, start=cfg.start, p=p)
    F = fates(phase, Y.reshape(-1, d)).reshape(P, M, n_scan)
    changed = F != a
    first = np.where(changed.any(-1), np.argmax(changed, -1), -1)
    lo = np.where(first > 0, s[np.maximum(first - 1, 0)], 0.0)
    hi = np.where(first >= 0, s[np.maximum(first, 0)], np.nan)
    dest = np.where(first >= 0, np.take_along_axis(F, np.maximum(first, 0)[..., None], -1)[..., 0],
                    a)
    live = first >= 0
    # bisection of every bracket together: lo keeps the attractor, hi does not
    pi, mi = np.nonzero(live)
    while live.any() and np.max(hi[live] - lo[live]) > tol:
        mid = 0.5 * (lo[pi, mi] + hi[pi, mi])
        fm = fates(ph[pi], orbit[ph[pi]] + mid[:, None] * E[mi])
        bad = fm != a
        hi[pi[bad], mi[bad]] = mid[bad]
        dest[pi[bad], mi[bad]] = fm[bad]
        lo[pi[~bad], mi[~bad]] = mid[~bad]
    shock = np.where(live, hi, np.nan)
    items = fates.items
    lab = np.array([items[int(x)]["label"] if x >= 0 else ("diverged" if x == DIVERGED_FATE else
                    "unresolved") for x in dest.ravel()]).reshape(P, M)
    lab = np.where(live, lab, "")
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
        {"shock": (("phase", "direction"), shock),
         "destination": (("phase", "direction"), dest.astype(np.int32)),
         "destination_label": (("phase", "direction"), lab.astype(str)),
         "state": (("phase", "dim"), orbit[ph]), "direction_vector": (("direction", "dim"), E)},
        coords={"phase": ph, "direction": names, "dim": list(sys.state_names)})
    ds.attrs.update(result_attrs(
        "shock_robustness", system, prepared=sys, attractor=a, label=entry["label"],
        micro_period=p, max_shock=float(max_shock), n_scan=int(n_scan), tol=float(tol),
        directions=directions if isinstance(directions, str) else "array",
        catalogue=fates.runner.cat.to_json(),
        **{k: (json.dumps(v) if isinstance(v, list) else v) for k, v in mfs.items()},
        note="destination -3: no fatal shock up to max_shock along that line"))
    return ds
