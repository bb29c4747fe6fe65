"""Diagnosis from rig records (MODEL.md §7): cluster signatures of a measured signal, and what
changed against a healthy baseline.

- `signature`: the per-mesh Poincaré section of a DTE (or TE) record from the signal alone —
  sampled at one mesh phase, a delay coordinate (or a local velocity estimate) as the second
  coordinate — and its period, clusters and points per cluster, named as `gj.classify`
  names them (P-n, N-n; ``aperiodic`` when no period repeats within the noise).
- `diagnose`: per-tooth deviation changes and stiffness changes between a baseline fit and a
  current record (or fit), with standard errors from both fits' covariances (scaled by the
  residuals' autocorrelation), z-scores, a family-wise multiple-comparison correction, and a
  plain sentence.
- `synthetic_encoders`: encoder signals of a pair running with a wandering speed (through
  `gj.run_up`), with noise and dropouts, for tests, notebooks and benchmarks.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .._systems.base import as_system
from .._systems.capabilities import AbstractMeshing, AbstractVariableSpeed, require

if TYPE_CHECKING:  # for the annotations only (imported where they are used)
    import pandas as pd

    from .._identification.fit import Fit

__all__ = ["Signature", "signature", "Diagnosis", "diagnose", "synthetic_encoders"]


# ---------------------------------------------------------------------------------------
# Signatures
# ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Signature:
    """The cluster signature of a signal (see `signature`).

    - ``label`` (``"P-n"``, ``"N-n"`` or ``"aperiodic"``), ``micro_period`` p (meshes; 0 if
      none), ``macro_period`` n = p / r, ``r``, ``n_clusters`` c and ``cluster_sizes``
      (descending): the names of `gj.classify`.
    - ``points`` (M, 2): the per-mesh section, one point per whole mesh of the record, in
      units of b (NaN where a sample is missing); ``first_mesh``: the mesh of points[0].
    - ``orbit`` (p, 2): the p section points of one period, averaged over the repeats in the
      record (noise averaged down); ``cluster_id`` (p,): their clusters.
    - ``noise``: the noise level used [units of b]; ``residual``: the period test's
      rms(w_{k+p} − w_k) / (√2 noise) for the p found (for aperiodic signals, the smallest
      over the candidates); ``coordinates``, ``phase``, ``delay``, ``source``: the settings.
    """

    label: str
    micro_period: int
    macro_period: int
    r: int
    n_clusters: int
    cluster_sizes: tuple
    points: np.ndarray
    orbit: np.ndarray | None
    cluster_id: np.ndarray | None
    first_mesh: int
    noise: float
    residual: float
    coordinates: str
    phase: float
    delay: float
    source: str

    def summary(self) -> str:
        sizes = list(self.cluster_sizes)
        return (f"{self.label}: p = {self.micro_period}, n = {self.macro_period}, r = {self.r}, "
                f"c = {self.n_clusters} {sizes}; noise {self.noise:.3g} b, period residual "
                f"{self.residual:.3g}; {len(self.points)} meshes of a {self.source} "
                f"({self.coordinates} coordinates)")

    def __repr__(self):
        return f"Signature({self.summary()})"


def _signal(source, pair, r, b):
    """(x (M, spm) in units of b, first mesh, spm, r, b [m], ω_n T_m, what it is)."""
    from .._identification.fit import Fit, mesh_layout
    from .._identification.record import TERecord

    if isinstance(source, Fit):
        pair = source.pair if pair is None else pair
        ok = np.isfinite(source.model)  # the model on the record's whole meshes
        i0, i1 = int(np.argmax(ok)), len(ok) - int(np.argmax(ok[::-1]))
        # t = 0 stays at the start of mesh first_mesh: the model keeps the record's times
        rec = TERecord(source.t[i0:i1], source.model[i0:i1], quantity=source.quantity,
                       omega_m=source.pair.omega_m, first_mesh=source.first_mesh)
        what = "fitted model"
    elif isinstance(source, TERecord):
        rec, what = source, f"{source.quantity} record"
    else:
        raise TypeError(f"signature needs a gj.TERecord or a gj.Fit, got {type(source).__name__}")
    if pair is not None:
        meshing = require(as_system(pair), AbstractMeshing, "signature's pair")
        b = meshing.length_scale if b is None else b
        r = meshing.r if r is None else r
        wnT = float(meshing.step_time)  # ω_n T_m: one mesh in units of τ
    else:
        wnT = None
    if b is None or r is None:
        raise ValueError("signature needs the backlash and the combination period: give pair= "
                         "(a gj.GearPair), or b= (half the backlash, m) and r=")
    if not (isinstance(b, (int, float)) and math.isfinite(b) and b > 0):
        raise ValueError(f"b must be half the backlash, a positive length (m), got {b!r}")
    if isinstance(r, bool) or int(r) != r or r < 1:
        raise ValueError(f"r must be a combination period >= 1 (meshes), got {r!r}")
    first = 0 if rec.first_mesh is None else rec.first_mesh
    spm, i0, mesh0, n_whole = mesh_layout(rec, first)
    x = rec.values[i0:i0 + n_whole * spm].reshape(n_whole, spm) / b
    return x, mesh0, spm, int(r), float(b), wnT, what


def _section(x, spm, coordinates, phase, delay, wnT):
    """The per-mesh section (M, 2) of the signal x (M, spm): x̄ at ``phase`` and, as the
    second coordinate, x̄ ``delay`` of a mesh later or the velocity x̄' (per unit τ)."""
    flat = x.reshape(-1)
    j0 = int(round(phase * spm)) % spm
    idx = np.arange(len(x)) * spm + j0
    if coordinates == "delay":
        jd = int(round(delay * spm))
        if jd < 1:
            raise ValueError(f"delay {delay!r} is less than one sample ({1 / spm:.3g} of a mesh)")
        second = np.where(idx + jd < len(flat), flat[np.minimum(idx + jd, len(flat) - 1)], np.nan)
    else:
        if wnT is None:
            raise ValueError("coordinates='velocity' needs pair= (for ω_n: the velocity per "
                             "unit τ)")
        h = wnT / spm
        offs = np.arange(-2, 3)
        V = np.polynomial.polynomial.polyvander(offs * h, 2)
        pinv = np.linalg.pinv(V)[1]  # the slope at the centre
        ii = idx[:, None] + offs[None, :]
        inside = (ii >= 0) & (ii < len(flat))
        vals = np.where(inside, flat[np.clip(ii, 0, len(flat) - 1)], np.nan)
        second = vals @ pinv
    return np.stack([flat[idx], second], axis=1)


def _period_misfits(x, r, max_period):
    """rms(x_{k+p} − x_k) over whole mesh waveforms for p = n r, n = 1 … n_max."""
    M = len(x)
    n_max = M // (2 * r)
    if max_period is not None:
        n_max = min(n_max, int(max_period))
    if n_max < 1:
        raise ValueError(f"the record has {M} meshes; a period test of r = {r} needs at least "
                         f"{2 * r} (two combination cycles)")
    rms = []
    for n in range(1, n_max + 1):
        p = n * r
        dd = x[p:] - x[:-p]
        rms.append(float(np.sqrt(np.nanmean(dd * dd))))
    return np.asarray(rms)


def _noise_level(x, rms, noise, b_m):
    """The noise in units of b: ``noise`` [m] when given, else the smaller of the robust
    second-difference estimate and the best period's misfit / √2."""
    if noise is not None:
        if not (isinstance(noise, (int, float)) and noise >= 0):
            raise ValueError(f"noise must be a standard deviation >= 0 (m), got {noise!r}")
        return float(noise) / b_m
    d2 = np.diff(x.reshape(-1), 2)
    d2 = d2[np.isfinite(d2)]
    sigma2 = float(np.median(np.abs(d2)) / 0.6745 / math.sqrt(6)) if len(d2) else 0.0
    return min(sigma2, float(np.nanmin(rms)) / math.sqrt(2))


def signature(source, *, pair=None, r: int | None = None, b: float | None = None,
              coordinates: str = "delay", phase: float = 0.0, delay: float = 0.25,
              n_transient: int = 0, max_period: int | None = None, cluster_tol: float = 0.1,
              noise: float | None = None, threshold: float = 1.5) -> Signature:
    """The cluster signature of a measured signal, from the DTE samples alone.

    **Arguments:**
    - ``source``: a `gj.TERecord` (with a whole number of samples per mesh: resample first)
      or a `gj.Fit` (its fitted model on the record: the signature to compare with).
    - ``pair`` (a `gj.GearPair`, or any system with the capability `gj.AbstractMeshing`:
      its length scale b, its combination period r and its mesh period; another is refused
      with a TypeError naming the capability), or ``b`` [m] and ``r``; a Fit gives its own
      pair.
    - ``coordinates``: ``"delay"`` — the point of mesh k is (x̄ at ``phase``, x̄ ``delay``
      of a mesh later), both in units of b; or ``"velocity"`` — (x̄, x̄') at ``phase``, the
      velocity per unit τ from a local quadratic fit of 5 samples (needs ``pair`` for ω_n),
      the coordinates of `gj.classify`'s Σ_μ when ``phase = 0``.
    - ``phase``, ``delay``: fractions of a mesh (rounded to samples).
    - ``n_transient``: meshes dropped at the start; ``max_period``: the largest n tried
      (default: half the record).
    - ``noise`` [m]: the measurement noise; default estimated from the record (the smaller
      of the robust second-difference estimate and the best period's misfit / √2).
    - ``threshold``: a period p is accepted when the rms difference of whole mesh waveforms
      p meshes apart is at most ``threshold`` · √2 · noise (plus 1e-6 of the scale, for
      noise-free signals); the smallest such multiple of r is the period.
    - ``cluster_tol``: as in `gj.classify` (single linkage at ``cluster_tol`` · scale,
      scale = max(extent of the points, 1) in units of b).

    **Returns:** a `Signature`.
    """
    from .._analyses.sections import clusters

    if coordinates not in ("delay", "velocity"):
        raise ValueError(f"coordinates must be 'delay' or 'velocity', got {coordinates!r}")
    for name, val, lo, hi in (("phase", phase, 0.0, 1.0), ("delay", delay, 0.0, 1.0)):
        if not (isinstance(val, (int, float)) and lo <= val < hi):
            raise ValueError(f"{name} must be a fraction of a mesh in [0, 1), got {val!r}")
    if not (isinstance(threshold, (int, float)) and threshold > 1):
        raise ValueError(f"threshold must be > 1 (a multiple of the noise), got {threshold!r}")
    x, mesh0, spm, r, b_m, wnT, what = _signal(source, pair, r, b)
    nt = int(n_transient)
    if nt < 0 or nt >= len(x) - 2:
        raise ValueError(f"n_transient must be in [0, {len(x) - 2}) meshes, got {n_transient!r}")
    x, mesh0 = x[nt:], mesh0 + nt
    points = _section(x, spm, coordinates, phase, delay, wnT)
    rms = _period_misfits(x, r, max_period)
    sig = _noise_level(x, rms, noise, b_m)
    ok_pts = np.all(np.isfinite(points), axis=1)
    scale = max(float(np.max(np.ptp(points[ok_pts], axis=0))) if ok_pts.any() else 0.0, 1.0)
    hit = np.nonzero(rms <= threshold * math.sqrt(2) * sig + 1e-6 * scale)[0]
    ratio = rms / max(math.sqrt(2) * sig, 1e-300)
    common = dict(r=r, points=points, first_mesh=mesh0, noise=sig, coordinates=coordinates,
                  phase=float(phase), delay=float(delay), source=what)
    if len(hit) == 0:
        return Signature(label="aperiodic", micro_period=0, macro_period=0, n_clusters=0,
                         cluster_sizes=(), orbit=None, cluster_id=None,
                         residual=float(np.min(ratio)), **common)
    n = int(hit[0]) + 1
    p = n * r
    reps = len(x) // p
    orbit = np.nanmean(points[:reps * p].reshape(reps, p, 2), axis=0)
    if np.any(~np.isfinite(orbit)):
        raise ValueError("signature: some section points of the period are missing in every "
                         "repeat (dropouts); use a longer record")
    ids, count, sizes, _ = clusters(orbit[None], np.array([cluster_tol * scale]))
    return Signature(label=f"{'P' if r == 1 else 'N'}-{n}", micro_period=p, macro_period=n,
                     n_clusters=int(count[0]),
                     cluster_sizes=tuple(int(s) for s in sizes[0] if s > 0),
                     orbit=orbit, cluster_id=ids[0], residual=float(ratio[n - 1]), **common)


# ---------------------------------------------------------------------------------------
# Change detection
# ---------------------------------------------------------------------------------------
_PART = {"delta_p": "pinion tooth", "delta_g": "gear tooth",
         "stiffness_harmonics": "stiffness harmonic", "stiffness_phases": "stiffness phase",
         "te_harmonics": "static-error harmonic", "te_phases": "static-error phase"}


@dataclasses.dataclass(frozen=True)
class Diagnosis:
    """What changed between a baseline and a current fit (see `diagnose`).

    - ``table``: a pandas DataFrame, one row per tested parameter (``delta_p[7]``, …) with
      ``part`` and ``index``, ``baseline``, ``current``, ``change`` (for tooth deviations:
      against the gear's unchanged teeth), ``se``, ``z``, ``p`` (two-sided), ``p_adjusted``
      (``correction`` over the family of all rows), ``significant`` and ``unit``.
    - ``sentence``: the finding in plain words; ``alpha``: the family-wise false-alarm rate.
    - ``variance_factor``: (baseline, current) factors the covariances were scaled by (the
      residuals' autocorrelation over one mesh; 1 for white residuals).
    - ``reference``: per gear, the teeth whose mean is the zero of its changes.
    - ``baseline``, ``current``: the two `gj.Fit`; ``notes``.
    """

    table: pd.DataFrame
    sentence: str
    alpha: float
    correction: str
    variance_factor: tuple
    reference: dict
    baseline: Fit
    current: Fit
    notes: tuple

    @property
    def changed(self):
        """The rows found significant."""
        return self.table[self.table["significant"]]

    def summary(self) -> str:
        lines = [self.sentence, f"alpha {self.alpha} family-wise ({self.correction}, "
                 f"{len(self.table)} tests); variance factors baseline "
                 f"{self.variance_factor[0]:.3g}, current {self.variance_factor[1]:.3g}"]
        lines += [f"note: {n}" for n in self.notes]
        for name, row in self.table.iterrows():
            lines.append(f"  {name:<24s} {row['change']: .4g} ± {row['se']:.3g} {row['unit']}  "
                         f"z {row['z']: .2f}  p_adj {row['p_adjusted']:.3g}"
                         + ("  *" if row["significant"] else ""))
        return "\n".join(lines)

    def __str__(self):
        return self.sentence

    def __repr__(self):
        return f"Diagnosis({self.sentence!r})"

    def save(self, directory):
        """Write ``diagnosis.csv`` (the table), ``diagnosis.json``, ``summary.txt`` and both
        fits (``baseline/``, ``current/``: `Fit.save`); `Diagnosis.load` reads it back."""
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        self.table.to_csv(out / "diagnosis.csv")
        meta = dict(sentence=self.sentence, alpha=self.alpha, correction=self.correction,
                    variance_factor=list(self.variance_factor),
                    reference={k: list(map(int, v)) for k, v in self.reference.items()},
                    notes=list(self.notes))
        (out / "diagnosis.json").write_text(json.dumps(meta, indent=1) + "\n")
        (out / "summary.txt").write_text(self.summary() + "\n")
        self.baseline.save(out / "baseline")
        self.current.save(out / "current")
        return out

    @classmethod
    def load(cls, directory) -> "Diagnosis":
        import pandas as pd

        from .._identification.fit import Fit

        d = Path(directory)
        if not (d / "diagnosis.json").exists():
            raise ValueError(f"{str(d)!r} is not a saved gj.Diagnosis (diagnosis.json missing)")
        meta = json.loads((d / "diagnosis.json").read_text())
        table = pd.read_csv(d / "diagnosis.csv", index_col="parameter")
        return cls(table=table, sentence=meta["sentence"], alpha=meta["alpha"],
                   correction=meta["correction"], variance_factor=tuple(meta["variance_factor"]),
                   reference={k: np.asarray(v) for k, v in meta["reference"].items()},
                   baseline=Fit.load(d / "baseline"), current=Fit.load(d / "current"),
                   notes=tuple(meta["notes"]))


def _variance_factor(fit):
    """Long-run variance factor of the residuals over one mesh of lags (Bartlett weights),
    at least 1: the white-noise covariance s² (JᵀJ)⁻¹ scaled by it covers residuals that are
    correlated over a few samples (resampling, unmodelled smooth errors)."""
    res = np.asarray(fit.residual, dtype=float)
    ok = np.isfinite(res)
    if ok.sum() < 16:
        return 1.0
    dt = (fit.t[-1] - fit.t[0]) / (len(fit.t) - 1)
    spm = max(2, int(round(2 * math.pi / fit.pair.omega_m / dt)))
    z = np.where(ok, res - np.mean(res[ok]), 0.0)
    c0 = float(np.sum(z * z))
    f = 1.0
    for k in range(1, spm + 1):
        both = ok[k:] & ok[:-k]
        rho = float(np.sum(z[k:] * z[:-k])) / c0 * ok.sum() / max(both.sum(), 1)
        f += 2 * (1 - k / (spm + 1)) * rho
    return max(1.0, f)


def _check_same_pair(record, base_pair):
    """Raises when the record (or fit) is of another pair than the baseline."""
    from .._identification.fit import Fit

    if isinstance(record, Fit):
        other = record.pair
        teeth = (other.Zp, other.Zg)
        where = "the current fit"
    else:
        other = None
        teeth = record.teeth
        where = "the record (record.teeth)"
    if teeth is not None and tuple(teeth) != (base_pair.Zp, base_pair.Zg):
        raise ValueError(f"baseline is for a {base_pair.Zp}/{base_pair.Zg} pair but {where} is "
                         f"for {teeth[0]}/{teeth[1]} teeth: a baseline must be of the same pair")
    gb = _geometry(base_pair)
    go = _geometry(other) if other is not None else None
    if gb is not None and go is not None:
        for name in ("module", "pressure_angle_deg", "profile_shift"):
            a, c = getattr(gb, name, None), getattr(go, name, None)
            if a is not None and c is not None and not np.allclose(a, c, rtol=1e-6):
                raise ValueError(f"baseline {name} {a!r} but the current fit's {c!r}: a baseline "
                                 "must be of the same pair")
    if gb is not None and other is None and record.base_radii is not None:
        rb = _base_radii(gb)
        if not np.allclose(rb, record.base_radii, rtol=1e-3):
            raise ValueError(f"the record's base_radii {tuple(record.base_radii)} m differ from "
                             f"the baseline pair's ({rb[0]:.6g}, {rb[1]:.6g}) m (module "
                             f"{gb.module!r}): a baseline must be of the same pair")


def _geometry(pair):
    if pair is None or getattr(pair, "geometry", None) is None:
        return None
    from .._core.geometry import GearGeometry

    return GearGeometry.from_json(pair.geometry)


def _base_radii(geo):
    return tuple(float(v) for v in geo.base_radius)


def _holm(p, method):
    p = np.asarray(p, dtype=float)
    m = len(p)
    if method == "bonferroni":
        return np.minimum(1.0, p * m)
    order = np.argsort(p)
    adj = np.empty(m)
    run = 0.0
    for i, j in enumerate(order):
        run = max(run, min(1.0, (m - i) * p[j]))
        adj[j] = run
    return adj


def _norm_sf2(z):
    """Two-sided normal p-value of |z|."""
    return np.array([math.erfc(abs(v) / math.sqrt(2)) if np.isfinite(v) else 1.0 for v in z])


def _both_fits(record, baseline, template, free, opts, notes):
    """(the baseline fit, the current fit): records are fitted, fits used as they are."""
    from .._core.gearpair import GearPair
    from .._identification.fit import Fit, fit
    from .._identification.record import TERecord

    if isinstance(baseline, TERecord):
        if not isinstance(template, GearPair):
            raise ValueError("baseline is a record: give template= (a gj.GearPair) to fit it")
        base = fit(baseline, template, free=free or ("stiffness_harmonics", "stiffness_phases",
                                                     "delta_p", "delta_g"), **opts)
        notes.append("baseline fitted from its record")
    elif isinstance(baseline, Fit):
        base = baseline
    else:
        raise TypeError(f"baseline must be a gj.Fit (or gj.Fit.load(dir)) or a gj.TERecord, got "
                        f"{type(baseline).__name__}")
    _check_same_pair(record, base.pair)
    if isinstance(record, TERecord):
        cur = fit(record, base.pair, free=free or base.free, gauge=base.gauge_field or "delta_g",
                  **opts)
    elif isinstance(record, Fit):
        cur = record
    else:
        raise TypeError(f"record must be a gj.TERecord or a gj.Fit, got {type(record).__name__}")
    if not cur.converged:
        notes.append("the current fit did not converge: its standard errors may be optimistic")
    w_b, w_c = base.pair.omega_m, cur.pair.omega_m
    if abs(w_c / w_b - 1) > 0.05:
        notes.append(f"the records run at different speeds (mesh frequency {w_b:.5g} and "
                     f"{w_c:.5g} rad/s): speed-dependent fields may differ for that reason")
    return base, cur


def _shared_changes(base, cur, variance_factors):
    """(the names both fits share, their fields, their rows in the baseline's table, baseline
    and current values, the raw changes (phases on the circle), their covariance C_b + C_c,
    each scaled by its fit's variance factor)."""
    names = [n for n in base.table.index if n in set(cur.table.index)]
    if not names:
        raise ValueError(f"the fits share no parameter: baseline free {list(base.free)}, current "
                         f"free {list(cur.free)}")
    ib = [list(base.table.index).index(n) for n in names]
    ic = [list(cur.table.index).index(n) for n in names]
    vb = base.table["value"].to_numpy()[ib]
    vc = cur.table["value"].to_numpy()[ic]
    fb, fc = variance_factors
    C = (fb * np.asarray(base.covariance)[np.ix_(ib, ib)]
         + fc * np.asarray(cur.covariance)[np.ix_(ic, ic)])
    field = np.array([n.split("[")[0] for n in names])
    d = vc - vb
    phase = np.isin(field, ["stiffness_phases", "te_phases", "force_phases"])
    d[phase] = (d[phase] + math.pi) % (2 * math.pi) - math.pi
    return names, field, ib, vb, vc, d, C


def _tooth_changes(d, C, field, test):
    """(changes, standard errors, the test's (z, p, p_adjusted, flagged), the reference teeth
    per gear): each gear's tooth changes measured against the mean change of its unflagged
    teeth, starting from the median and iterated until the flagged set is stable."""
    groups = {f: np.flatnonzero(field == f) for f in ("delta_p", "delta_g") if np.any(field == f)}
    # first pass: each gear's median change is its zero (robust to a few changed teeth)
    change = d.copy()
    for g in groups.values():
        change[g] = d[g] - np.median(d[g])
    *_, flagged = test(change, np.sqrt(np.maximum(np.diag(C), 0.0)))
    reference = {}
    for _ in range(20):
        A = np.eye(len(d))
        for f, g in groups.items():
            ref = g[~flagged[g]]
            if len(ref) < max(2, len(g) // 2):
                ref = g  # most teeth changed: measure against them all (noted by diagnose)
            A[np.ix_(g, g)] -= np.isin(g, ref)[None, :] / len(ref)
            reference[f] = ref - g[0]
        change = A @ d
        se = np.sqrt(np.maximum(np.diag(A @ C @ A.T), 0.0))
        result = test(change, se)
        if np.array_equal(result[-1], flagged):
            break
        flagged = result[-1]
    return change, se, result, reference, groups


def diagnose(record, baseline, *, template=None, free=None, alpha: float = 0.01,
             correction: str = "holm", fit_options: dict | None = None) -> Diagnosis:
    """What changed since the healthy baseline, and is it significant.

    **Arguments:**
    - ``record``: the current `gj.TERecord` (it is fitted with the baseline's free fields,
      starting from the baseline's pair) or an already fitted `gj.Fit`.
    - ``baseline``: a `gj.Fit` of the healthy state (`Fit.load` reads a saved one), or a
      healthy `gj.TERecord` (then fitted first, from ``template`` with ``free``).
    - ``alpha``: the family-wise false-alarm rate: the chance that anything at all is flagged
      when nothing changed. ``correction``: ``"holm"`` (Holm–Bonferroni, default) or
      ``"bonferroni"``, over every tested row.
    - ``fit_options``: keyword arguments for `gj.fit` (``segment_meshes``, …).

    **Method:** for every parameter both fits share, the change is current − baseline with
    covariance C_b + C_c (independent records), each fit's covariance scaled by its residuals'
    long-run variance factor (one mesh of lags). Only differences of pitch deviations are
    observable, and an encoder record's zero is unknown, so a common change of all teeth of
    one gear (a rotation of that gear) is no tooth change: each gear's changes are measured
    against the mean change of its unchanged teeth (found iteratively: starting from the
    median, the flagged teeth leave the reference until the flagged set is stable), with the
    covariance carried through that linear map. z = change / se, two-sided normal p-values,
    adjusted over the family; a row is significant when its adjusted p ≤ alpha. Phases are
    compared on the circle.

    **Returns:** a `Diagnosis`; ``str(diagnosis)`` is the sentence.
    """
    import pandas as pd

    if not (isinstance(alpha, (int, float)) and 0 < alpha < 1):
        raise ValueError(f"alpha must be a false-alarm rate in (0, 1), got {alpha!r}")
    if correction not in ("holm", "bonferroni"):
        raise ValueError(f"correction must be 'holm' or 'bonferroni', got {correction!r}")
    notes: list[str] = []
    base, cur = _both_fits(record, baseline, template, free, dict(fit_options or {}), notes)
    fb, fc = _variance_factor(base), _variance_factor(cur)
    names, field, ib, vb, vc, d, C = _shared_changes(base, cur, (fb, fc))
    bad = ~np.isfinite(np.diag(C))
    if np.any(bad):
        notes.append(f"{int(bad.sum())} parameters are not identifiable in a fit (infinite "
                     "standard error): never flagged")

    def test(change, se):
        z = np.where(bad | (se == 0), 0.0, change / np.where(se > 0, se, 1.0))
        p = _norm_sf2(z)
        p_adj = _holm(p, correction)
        return z, p, p_adj, (p_adj <= alpha) & ~bad

    change, se, (z, p, p_adj, flagged), reference, groups = _tooth_changes(
        d, np.where(np.isfinite(C), C, 0.0), field, test)
    for f, g in groups.items():
        if len(reference[f]) == len(g) and np.any(flagged[g]):
            notes.append(f"{_PART[f]}s: more than half changed, so their changes are measured "
                         "against the mean of all of them")
    index = [int(n.split("[")[1].rstrip("]")) if "[" in n else 0 for n in names]
    table = pd.DataFrame({"part": [_PART.get(f, f) for f in field], "index": index,
                          "baseline": vb, "current": vc, "change": change, "se": se, "z": z,
                          "p": p, "p_adjusted": p_adj, "significant": flagged,
                          "unit": base.table["unit"].to_numpy()[ib]},
                         index=pd.Index(names, name="parameter"))
    return Diagnosis(table=table, sentence=_sentence(table, alpha, correction), alpha=float(alpha),
                     correction=correction, variance_factor=(fb, fc), reference=reference,
                     baseline=base, current=cur, notes=tuple(notes))


def _fmt(value, se, unit):
    if unit == "m":
        return f"{value * 1e6:+.3g} ± {se * 1e6:.2g} μm"
    if unit == "rad":
        return f"{value:+.3g} ± {se:.2g} rad"
    return f"{value:+.3g} ± {se:.2g}" + ("" if unit in ("-", "") else f" {unit}")


def _sentence(table, alpha, correction):
    sig = table[table["significant"]].sort_values("z", key=np.abs, ascending=False)
    fam = (f"family-wise false-alarm rate {100 * alpha:.3g} % over {len(table)} tests, "
           f"{'Holm' if correction == 'holm' else 'Bonferroni'}")
    if len(sig) == 0:
        j = int(np.argmax(np.abs(table["z"].to_numpy())))
        row = table.iloc[j]
        return (f"No significant change ({fam}); the largest is {row['part']} {row['index']}: "
                f"{_fmt(row['change'], row['se'], row['unit'])}, z = {row['z']:.2f}.")
    parts = [f"{row['part']} {row['index']}: {_fmt(row['change'], row['se'], row['unit'])}, "
             "significant" for _, row in sig.iterrows()]
    return "; ".join(parts) + f"; nothing else changed ({fam})."


# ---------------------------------------------------------------------------------------
# Synthetic encoder signals
# ---------------------------------------------------------------------------------------
def synthetic_encoders(pair, n_meshes: int, *, speed_wander: float = 0.01,
                       wander_meshes: float = 97.0, samples_per_mesh: int = 16,
                       noise: float = 0.0, dropouts: float = 0.0, base_radii=None,
                       n_transient: int = 300, seed: int = 0) -> dict:
    """Encoder signals of ``pair`` running at a wandering speed, as a rig records them.

    ``pair``: a `gj.GearPair` (SI), or any system with the capabilities
    `gj.AbstractVariableSpeed` (the run-up) and `gj.AbstractMeshing` (teeth, length and
    time scales, static error; its times converted to s); another is refused with a
    TypeError naming the capability missing.

    The mesh frequency is ω_m (1 + ``speed_wander`` sin(2π t / (``wander_meshes`` T_m)));
    the motion (settled over ``n_transient`` meshes at the mean speed) is integrated by
    `gj.run_up` (the mesh phase as the independent variable), so the samples, uniform in
    time at ``samples_per_mesh`` per mean mesh, are not uniform in the mesh angle. The
    pinion's angle is φ / Z_p, the gear's (R_bp θ_p − TE) / R_bg with TE = x + e(φ) [m]
    plus Gaussian ``noise`` [m]; a fraction ``dropouts`` of the samples is lost in stretches
    of 1–8 samples (NaN angles). Tachos pulse at the start of each tooth 0's mesh.
    ``base_radii`` default: the pair's geometry, else Z · 1 mm.

    **Returns:** a dict with ``t``, ``theta_p``, ``theta_g`` [rad], ``tacho``, ``tacho_g``
    [s], ``base_radii``, ``teeth`` and ``first_mesh`` (the mesh at t = 0) — the arguments
    of `gj.TERecord.from_encoders`.
    """
    from scipy.interpolate import CubicSpline

    from .._core import validate as _validate

    what = "synthetic_encoders"
    sys = require(require(as_system(pair), AbstractVariableSpeed, what), AbstractMeshing, what)
    n_meshes = _validate.count("n_meshes", n_meshes, 2)
    spm = _validate.count("samples_per_mesh", samples_per_mesh, 2)
    a = float(speed_wander)
    if not (0 <= a < 0.5):
        raise ValueError("speed_wander must be a relative amplitude in [0, 0.5), got "
                         f"{speed_wander!r}")
    if not (0 <= dropouts < 0.5):
        raise ValueError(f"dropouts must be a fraction of samples in [0, 0.5), got {dropouts!r}")
    up = 4 * spm  # the phase-uniform samples the time-uniform ones are interpolated from
    t_ph, x, k0, Tm = _wandering_run(pair, sys, n_meshes, a, wander_meshes, up, n_transient)
    nm = len(x) // up
    phi = 2 * math.pi * (np.arange(nm * up) / up)  # mesh phase from mesh k0's start
    b = sys.length_scale
    # the TE: DTE plus the static error e(φ) at the mesh phase
    te = (x + np.asarray(sys.static_error(phi % (2 * math.pi)))) * b
    t = np.arange(0.0, t_ph[-1], Tm / spm)
    t = t[t <= t_ph[-1]]
    phi_t = CubicSpline(t_ph, phi)(t)
    te_t = CubicSpline(phi, te)(phi_t)
    rng = np.random.default_rng(seed)
    te_t = te_t + (rng.normal(0.0, noise, len(t)) if noise > 0 else 0.0)
    Zp, Zg = sys.teeth
    if base_radii is None:
        geo = _geometry(pair)
        base_radii = _base_radii(geo) if geo is not None else (Zp * 1e-3, Zg * 1e-3)
    Rp, Rg = (float(v) for v in base_radii)
    thp = (phi_t + 2 * math.pi * k0) / Zp
    thg = (Rp * thp - te_t) / Rg
    if dropouts > 0:
        lost = np.zeros(len(t), bool)
        while lost.mean() < dropouts:
            i = int(rng.integers(0, len(t)))
            lost[i:i + int(rng.integers(1, 9))] = True
        thp, thg = np.where(lost, np.nan, thp), np.where(lost, np.nan, thg)
    ph_abs = phi + 2 * math.pi * k0
    kp = np.arange(math.ceil(k0 / Zp), (k0 + nm) // Zp + 1) * Zp
    kg = np.arange(math.ceil(k0 / Zg), (k0 + nm) // Zg + 1) * Zg
    tp = np.interp(2 * math.pi * kp, ph_abs, t_ph, left=np.nan, right=np.nan)
    tg = np.interp(2 * math.pi * kg, ph_abs, t_ph, left=np.nan, right=np.nan)
    return dict(t=t, theta_p=thp, theta_g=thg, tacho=tp[np.isfinite(tp)],
                tacho_g=tg[np.isfinite(tg)], base_radii=(Rp, Rg), teeth=(Zp, Zg),
                first_mesh=k0)


def _wandering_run(pair, sys, n_meshes, a, wander_meshes, up, n_transient):
    """`gj.run_up` at the mean speed ω_m (1 + a sin(2π t / (wander_meshes T_m))): (the
    times [s] of its phase-uniform samples, x̄ at them (flat), the first mesh, T_m [s]). A
    `gj.GearPair` runs in SI (its speed ω_m, t in s); another system in its own time unit,
    converted to s by its `gj.AbstractMeshing.time_scale`."""
    import jax.numpy as jnp

    from .._core.gearpair import GearPair
    from .runup import run_up

    si = isinstance(pair, GearPair)
    w, scale = (pair.omega_m, 1.0) if si else (sys.speed, sys.time_scale)
    Tm = 2 * math.pi / w
    Tw = float(wander_meshes) * Tm

    def profile(t):
        return w * (1 + a * jnp.sin(2 * math.pi * t / Tw))

    ds = run_up(pair if si else sys, profile=profile, duration=(n_meshes + 1) * Tm, spm=up,
                n_transient=n_transient)
    t = ds["t"].values if si else ds[sys.time_unit].values * scale
    x = ds[sys.state_names[0]].values
    return (np.asarray(t).reshape(-1), np.asarray(x).reshape(-1), int(ds["mesh"].values[0]),
            Tm * scale)
