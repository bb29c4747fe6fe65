"""Rig records (MODEL.md §7): two shaft encoders and a once-per-revolution tacho, turned into
a transmission-error record on the mesh angle (order tracking).

A rig gives the pinion and gear angles θ_p(t), θ_g(t) (or the times of their encoder
pulses) and a tacho pulse per revolution. The transmission error is
TE = R_bp θ_p − R_bg θ_g; the mesh phase is φ = Z_p θ_p, measured from the start of
pinion tooth 0's mesh (the tacho). With a wandering speed, samples uniform in time are not
uniform in φ, so the TE is resampled to a whole number of samples per mesh of φ; the
record's time base is then φ / ω̄_m with ω̄_m the mean mesh frequency, which is what
`gj.fit` models (a constant speed: the speed's change is reported, not modelled).

Each decision is written into the record's ``notes``; what cannot be handled is refused
with an error naming the field and the value.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .._core import validate as _validate

__all__ = ["order_track", "pulses_to_angles", "read_encoder_columns", "interpolate_runs"]

_ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180, "rev": 2 * math.pi}


def interpolate_runs(x, y, x_new, gap_factor: float = 1.5):
    """y(x) at ``x_new`` by cubic splines over each run of valid samples.

    A sample is missing where x or y is NaN; a step of x longer than ``gap_factor`` times the
    median step is a gap (samples dropped from the series). Nothing is interpolated across a
    missing stretch or a gap, nor outside the data: those points are NaN."""
    from scipy.interpolate import CubicSpline

    x, y, x_new = (np.asarray(a, dtype=float) for a in (x, y, x_new))
    out = np.full(x_new.shape, np.nan)
    idx = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
    if len(idx) < 2:
        return out
    xs, ys = x[idx], y[idx]
    step = np.diff(xs)
    consecutive = np.diff(idx) == 1
    med = np.median(step[consecutive]) if np.any(consecutive) else np.median(step)
    brk = np.flatnonzero(~consecutive | (step > gap_factor * med))
    starts = np.concatenate([[0], brk + 1])
    ends = np.concatenate([brk, [len(xs) - 1]])
    for a, b in zip(starts, ends):
        if b - a < 1:
            continue
        sel = (x_new >= xs[a]) & (x_new <= xs[b])
        if not np.any(sel):
            continue
        if b - a >= 3:
            out[sel] = CubicSpline(xs[a:b + 1], ys[a:b + 1])(x_new[sel])
        else:
            out[sel] = np.interp(x_new[sel], xs[a:b + 1], ys[a:b + 1])
    return out


def _teeth(teeth):
    try:
        Zp, Zg = (int(z) for z in teeth)
        ok = all(int(z) == z for z in teeth)
    except (TypeError, ValueError):
        raise ValueError(f"teeth must be (Zp, Zg), two tooth counts, got {teeth!r}") from None
    if not ok or Zp < 1 or Zg < 1:
        raise ValueError(f"teeth must be (Zp, Zg), two positive integers, got {teeth!r}")
    return Zp, Zg


def _radii(base_radii, teeth, ratio_tol):
    try:
        Rp, Rg = (float(r) for r in base_radii)
    except (TypeError, ValueError):
        raise ValueError(f"base_radii must be (R_bp, R_bg) in m, got {base_radii!r}") from None
    if not all(math.isfinite(r) and r > 0 for r in (Rp, Rg)):
        raise ValueError(f"base_radii must be two positive radii (m), got {base_radii!r}")
    Zp, Zg = teeth
    rel = (Rp / Rg) / (Zp / Zg) - 1
    if abs(rel) > ratio_tol:
        raise ValueError(f"base_radii: R_bp / R_bg = {Rp / Rg:.6g}, but a spur pair's base radii "
                         f"are in the ratio of the teeth, Zp / Zg = {Zp}/{Zg} = {Zp / Zg:.6g} "
                         f"({100 * rel:+.3g} %; allowed ±{100 * ratio_tol:.3g} %, ratio_tol)")
    return Rp, Rg


def _times(name, t):
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"{name} must be a 1-d array of times (s), got shape {t.shape}")
    bad = ~np.isfinite(t)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"{name} must be finite: sample {i} is {t[i]!r}")
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0))
        raise ValueError(f"{name} must be increasing (sample times go backwards or repeat): "
                         f"{name}[{i + 1}] = {t[i + 1]!r} <= {name}[{i}] = {t[i]!r}")
    return t


def _monotonic(name, th, valid, unit_scale, unit):
    """(sign of the rotation); raises when the angle turns back or stands still."""
    iv = np.flatnonzero(valid)
    tv = th[iv]
    s = np.sign(tv[-1] - tv[0])
    if s == 0:
        raise ValueError(f"{name} does not turn: it starts and ends at {tv[0] / unit_scale!r} "
                         f"{unit}")
    d = s * np.diff(tv)
    if np.any(d <= 0):
        j = int(np.argmax(d <= 0))
        how = "backwards" if d[j] < 0 else "nowhere (two equal angles)"
        raise ValueError(f"{name} must be monotonic (a shaft encoder's angle turning one way): "
                         f"it goes {how} between samples {iv[j]} and {iv[j + 1]} "
                         f"({tv[j] / unit_scale!r} -> {tv[j + 1] / unit_scale!r} {unit})")
    return s


def _tacho_angles(name, shaft, pulses, t, th, Z):
    """Shaft angles at the tacho pulses; checks one revolution between consecutive pulses."""
    p = _times(name, np.atleast_1d(pulses))
    ang = interpolate_runs(t, th, p)
    inside = np.isfinite(ang)
    if not np.any(inside):
        raise ValueError(f"{name}: none of its {len(p)} pulses falls inside the encoder data "
                         f"(t = {t[0]:.6g} .. {t[-1]:.6g} s)")
    ang = ang[inside]
    revs = np.diff(ang) / (2 * math.pi)
    tol = 0.5 / Z  # half a tooth
    bad = np.abs(revs - np.round(revs)) > tol
    one = np.round(revs) != 1
    if np.any(bad | one):
        i = int(np.argmax(bad | one))
        raise ValueError(f"{name}: the {shaft} turns {revs[i]:.4g} revolutions between pulses "
                         f"{i} and {i + 1}; a once-per-revolution tacho sees 1 (within half a "
                         f"tooth, {tol:.3g} rev): check teeth, the tacho's pulses per "
                         "revolution, or the encoder's scale")
    return p[inside], ang


def _encoder_angles(t, theta_p, theta_g, sc, unit, teeth, ratio_tol, notes):
    """(θ_p, θ_g in rad, each counted in its own rotation sense; the samples with both
    angles); checks shapes, dropouts, monotony and the ratio of the turns to the teeth."""
    Zp, Zg = teeth
    ths = []
    for name, th in (("theta_p", theta_p), ("theta_g", theta_g)):
        th = np.asarray(th, dtype=float)
        if th.shape != t.shape:
            raise ValueError(f"{name} must have one angle per sample time: shape {th.shape}, "
                             f"t has {t.shape}")
        if np.any(np.isinf(th)):
            i = int(np.argmax(np.isinf(th)))
            raise ValueError(f"{name} must be finite or NaN (a dropout): sample {i} is {th[i]!r}")
        ths.append(th * sc)
    thp, thg = ths
    valid = np.isfinite(thp) & np.isfinite(thg)
    if valid.sum() < 8:
        raise ValueError(f"the encoders have {int(valid.sum())} samples with both angles; at "
                         "least 8 are needed")
    signs = [_monotonic(n, th, valid, sc, unit) for n, th in (("theta_p", thp), ("theta_g", thg))]
    for n, s in zip(("theta_p", "theta_g"), signs):
        if s < 0:
            notes.append(f"{n} decreases: counted in its own rotation sense")
    thp, thg = signs[0] * thp, signs[1] * thg
    iv = np.flatnonzero(valid)
    span_p, span_g = thp[iv[-1]] - thp[iv[0]], thg[iv[-1]] - thg[iv[0]]
    rel = (span_g / span_p) / (Zp / Zg) - 1
    if abs(rel) > ratio_tol:
        raise ValueError(f"theta_g / theta_p: the gear turns {span_g / (2 * math.pi):.6g} rev "
                         f"while the pinion turns {span_p / (2 * math.pi):.6g}, a ratio "
                         f"{span_g / span_p:.6g}; teeth {Zp}/{Zg} give {Zp / Zg:.6g} "
                         f"({100 * rel:+.3g} %, allowed ±{100 * ratio_tol:.3g} %): wrong teeth "
                         "or an encoder's scale (lines per revolution, unit)")
    return thp, thg, valid


def _mesh_phase_zero(tacho, t, thp, phi0, Zp, notes):
    """The mesh phase φ_ref at which a mesh of pinion tooth 0 starts: from the pinion's tacho
    pulses (their mean angle), or the first sample's phase when there is no tacho."""
    if tacho is None:
        notes.append("no tacho: mesh boundaries start at the first sample's pinion angle and the "
                     "teeth are numbered from it; where a mesh starts is then unknown")
        return phi0
    _, ang = _tacho_angles("tacho", "pinion", tacho, t, thp, Zp)
    revs = np.round((ang - ang[0]) / (2 * math.pi))
    jitter = ang - ang[0] - 2 * math.pi * revs  # within half a tooth (_tacho_angles)
    notes.append(f"tacho: {len(ang)} pinion pulses (the start of pinion tooth 0's mesh); "
                 f"mesh phase zero at their mean angle, jitter {np.std(Zp * jitter):.3g} rad "
                 "of mesh phase rms")
    return Zp * (ang[0] + np.mean(jitter))


def _gear_mesh_index(tacho_g, t, thp, thg, phi_ref, teeth, notes):
    """The mesh index (of the combination cycle) of the mesh starting at φ_ref, from the
    gear's tacho pulses placed against the pinion's mesh starts."""
    Zp, Zg = teeth
    pg, _ = _tacho_angles("tacho_g", "gear", tacho_g, t, thg, Zg)
    phig = Zp * interpolate_runs(t, thp, pg)
    frac = (phig - phi_ref) / (2 * math.pi)
    off = frac - np.round(frac)
    if np.max(np.abs(off)) > 0.25:
        i = int(np.argmax(np.abs(off)))
        raise ValueError(f"tacho_g: the gear's pulse {i} falls {off[i]:+.3g} of a mesh from a "
                         "mesh start of the pinion's tacho; both tachos mark the start of "
                         f"tooth 0's mesh, so this is inconsistent with the tooth counts "
                         f"{Zp}/{Zg} (or a tacho's angle)")
    D = int(np.round(frac[0]))
    g = math.gcd(Zp, Zg)
    sol = [Zp * a for a in range(Zg // g) if (Zp * a + D) % Zg == 0]
    if not sol:
        raise ValueError(f"tacho_g: the gear's tooth 0 starts meshing {D} meshes after the "
                         f"pinion's tooth 0; with {Zp}/{Zg} teeth that must be a multiple of "
                         f"gcd = {g} meshes: the tachos are inconsistent with the tooth counts")
    notes.append(f"tacho_g: the gear's tooth 0 meets the pinion {D} meshes after its tooth 0 "
                 f"(mesh index {sol[0]} at the pinion's first pulse)")
    return sol[0]


def _resample(phi_v, te_v, n_valid, n_samples, phi_ref, samples_per_mesh, notes):
    """(φ of the new samples, the TE there, samples per mesh, the first whole mesh's index
    from φ_ref): the TE on a whole number of samples per mesh of the pinion angle."""
    pv = phi_v[np.isfinite(phi_v)]
    n_mesh_f = (pv[-1] - pv[0]) / (2 * math.pi)
    if samples_per_mesh is None:
        spm = max(4, int(round(n_valid / n_mesh_f)))
    else:
        spm = _validate.count("samples_per_mesh", samples_per_mesh, 2)
    m_first = math.ceil((pv[0] - phi_ref) / (2 * math.pi) - 1e-9)
    count = int(math.floor(((pv[-1] - phi_ref) / (2 * math.pi) - m_first) * spm + 1e-9)) + 1
    if count < 2 * spm:
        raise ValueError(f"the encoders cover {n_mesh_f:.3g} meshes of the pinion angle; a "
                         "record needs at least two whole meshes")
    phi_new = phi_ref + 2 * math.pi * (m_first + np.arange(count) / spm)
    te_new = interpolate_runs(phi_v, te_v, phi_new)
    n_miss = int(np.sum(np.isnan(te_new)))
    notes.append(f"order tracking: {n_valid} encoder samples resampled to {spm} per mesh of the "
                 f"pinion angle over {count / spm:.6g} meshes (cubic splines, never across a "
                 "dropout)")
    if n_miss:
        miss = np.isnan(te_new)
        runs = int(np.sum(np.diff(np.concatenate([[0], miss.astype(int)])) == 1))
        notes.append(f"dropouts: {n_samples - n_valid} samples without both angles and gaps in "
                     f"t; {n_miss} resampled samples ({100 * n_miss / count:.3g} %) in {runs} "
                     "stretches are missing (NaN) and carry no weight in a fit")
    return phi_new, te_new, spm, m_first


def _detrend(te, phi, detrend, Zp, notes):
    """The TE less its offset (``"mean"``) or its best line in φ (``"linear"``)."""
    ok = np.isfinite(te)
    if detrend == "linear":
        A = np.stack([np.ones(ok.sum()), phi[ok] - phi[0]], axis=1)
        c, *_ = np.linalg.lstsq(A, te[ok], rcond=None)
        te = te - c[0] - c[1] * (phi - phi[0])
        notes.append(f"detrend linear: offset and a drift of {c[1] * 2 * math.pi * Zp * 1e6:+.4g} "
                     "um per pinion revolution removed (an encoder's scale or a slow drift; over a "
                     "record of whole combination cycles the line takes nothing of a periodic "
                     "pattern)")
    elif detrend == "mean":
        te = te - np.mean(te[ok])
        notes.append("detrend mean: the offset removed")
    else:
        notes.append("detrend None: the raw TE, its zero the encoders' zeros")
    notes.append("the TE's absolute zero is unknown (MODEL.md §7): a fit carries the offset in "
                 "the pinion deviations' mean")
    return te


def _mesh_speed(t, phi_v, mesh_starts, Zp, notes):
    """(the mean mesh frequency [rad/s], the per-mesh speed's peak relative deviation)."""
    ok = np.isfinite(phi_v)
    pv, tv = phi_v[ok], t[ok]
    w = (pv[-1] - pv[0]) / (tv[-1] - tv[0])
    dts = np.diff(interpolate_runs(phi_v, t, mesh_starts))
    dts = dts[np.isfinite(dts)]
    if len(dts):
        wk = 2 * math.pi / dts
        fluct = float(np.max(np.abs(wk / w - 1)))
        rms = float(np.std(wk / w))
    else:
        fluct = rms = float("nan")
    notes.append(f"mesh frequency {w:.6g} rad/s mean (pinion {w / Zp * 60 / (2 * math.pi):.5g} "
                 f"rpm), per mesh ±{100 * fluct:.3g} % peak, {100 * rms:.3g} % rms; the record's "
                 "time base is mesh angle / mean frequency, so a fit models the mean speed")
    return w, fluct


def order_track(t, theta_p, theta_g, *, base_radii, teeth, tacho=None, tacho_g=None,
                unit: str = "rad", samples_per_mesh: int | None = None,
                detrend: str | None = "linear", first_mesh: int | None = None,
                ratio_tol: float = 1e-3) -> dict:
    """The keyword arguments of a `TERecord` (``quantity="te"``, on the mesh angle) from two
    shaft encoders: every step and check of `TERecord.from_encoders`, which documents the
    arguments and makes the record."""
    Zp, Zg = _teeth(teeth)
    Rp, Rg = _radii(base_radii, (Zp, Zg), ratio_tol)
    if unit not in _ANGLE_UNITS:
        raise ValueError(f"unit must be one of {sorted(_ANGLE_UNITS)}, got {unit!r}")
    if detrend not in ("linear", "mean", None):
        raise ValueError(f"detrend must be 'linear', 'mean' or None, got {detrend!r}")
    t = _times("t", t)
    notes: list[str] = []
    thp, thg, valid = _encoder_angles(t, theta_p, theta_g, _ANGLE_UNITS[unit], unit, (Zp, Zg),
                                      ratio_tol, notes)
    # the angles, TE and mesh phase where both angles are known (NaN elsewhere)
    thp, thg = np.where(valid, thp, np.nan), np.where(valid, thg, np.nan)
    te, phi = Rp * thp - Rg * thg, Zp * thp
    iv = np.flatnonzero(valid)
    phi_ref = _mesh_phase_zero(tacho, t, thp, phi[iv[0]], Zp, notes)
    k_ref = None  # mesh index of the mesh starting at phi_ref, when both tachos are given
    if tacho_g is not None:
        if tacho is None:
            raise ValueError("tacho_g needs the pinion's tacho too (tacho): the gear's pulse is "
                             "placed against the pinion's mesh starts")
        k_ref = _gear_mesh_index(tacho_g, t, thp, thg, phi_ref, (Zp, Zg), notes)
    phi_new, te_new, spm, m_first = _resample(phi, te, len(iv), len(t), phi_ref,
                                              samples_per_mesh, notes)
    te_new = _detrend(te_new, phi_new, detrend, Zp, notes)
    w, fluct = _mesh_speed(t, phi, phi_new[::spm], Zp, notes)
    if first_mesh is not None:
        fm = first_mesh
        notes.append(f"first_mesh {first_mesh} given")
    elif k_ref is not None:
        fm = (k_ref + m_first) % (Zp * Zg // math.gcd(Zp, Zg))
    else:
        fm = None
    return dict(t=(phi_new - phi_new[0]) / w, values=te_new, quantity="te", unit="m", omega_m=w,
                first_mesh=fm, allow_missing=True, notes=notes, speed_fluctuation=fluct,
                teeth=(Zp, Zg), base_radii=(Rp, Rg))


def pulses_to_angles(pulses_p, pulses_g, lines):
    """(t, θ_p, θ_g, note) from encoder pulse times (``lines`` = (N_p, N_g) pulses per
    revolution): the pinion's angle is 2π n / N_p at its n-th pulse, the gear's angle at those
    times is interpolated from its own pulses (the elapsed-time method, monotone cubic; NaN
    outside the gear's pulses). A pulse interval over 1.7 times its neighbours' is a missed
    pulse, which would slip the angle count by a line: refused, naming the pulse."""
    from scipy.interpolate import PchipInterpolator

    try:
        Np, Ng = (int(n) for n in lines)
        ok = all(int(n) == n and n >= 1 for n in lines)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"lines must be (N_p, N_g), pulses per revolution of each encoder, got "
                         f"{lines!r}")
    tp, tg = _times("pulses_p", pulses_p), _times("pulses_g", pulses_g)
    for name, p in (("pulses_p", tp), ("pulses_g", tg)):
        if len(p) < 8:
            raise ValueError(f"{name}: {len(p)} pulses; at least 8 are needed")
        d = np.diff(p)
        nb = np.minimum(np.concatenate([[np.inf], d[:-1]]), np.concatenate([d[1:], [np.inf]]))
        bad = d > 1.7 * nb
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValueError(f"{name}: the interval after pulse {i} ({d[i]:.4g} s) is "
                             f"{d[i] / nb[i]:.3g} times its neighbours': a missed pulse, which "
                             "would slip the angle count by a line")
    thp = 2 * math.pi * np.arange(len(tp)) / Np
    thg = PchipInterpolator(tg, 2 * math.pi * np.arange(len(tg)) / Ng, extrapolate=False)(tp)
    note = (f"pulses: {len(tp)} pinion pulses ({Np}/rev) and {len(tg)} gear pulses ({Ng}/rev); "
            "the gear's angle at the pinion's pulses by monotone cubic interpolation "
            "(elapsed-time method)")
    return tp, thp, thg, note


def read_encoder_columns(path, unit: str | None = None) -> dict:
    """The arguments ``t, theta_p, theta_g, unit`` (and ``tacho``, ``tacho_g`` when present)
    of `TERecord.from_encoders` read from an encoder file (`gj.load_encoders` describes the
    CSV and NPZ layouts)."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"path {str(path)!r} does not exist")
    cols: dict = {}
    f_unit = None
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            for k in z.files:
                cols[k] = z[k]
        f_unit = str(cols.pop("unit")) if "unit" in cols else None
    elif path.suffix in (".csv", ".txt"):
        lines = [(n, ln) for n, ln in enumerate(path.read_text().splitlines(), start=1)
                 if ln.strip() and not ln.startswith("#")]
        if not lines:
            raise ValueError(f"{path.name}: empty file")
        header = [h.strip().lower() for h in lines[0][1].split(",")]
        names = [h.split("[")[0].strip() for h in header]
        for h in header:
            if h.startswith("theta_p[") or h.startswith("theta_g["):
                f_unit = h.split("[")[1].rstrip("]").strip()
        rows = []
        for n, ln in lines[1:]:
            cells = [c.strip() for c in ln.split(",")]
            if len(cells) != len(names):
                raise ValueError(f"{path.name}: line {n} has {len(cells)} cells, the header "
                                 f"{len(names)}")
            try:
                rows.append([float(c) if c else np.nan for c in cells])
            except ValueError as exc:
                raise ValueError(f"{path.name}: line {n} is not numeric ({exc})") from None
        data = np.array(rows, dtype=float).reshape(-1, len(names))
        cols = {nm: data[:, i] for i, nm in enumerate(names)}
    else:
        raise ValueError(f"path must be a .csv or .npz file, got {path.name!r}")
    missing = [c for c in ("t", "theta_p", "theta_g") if c not in cols]
    if missing:
        raise ValueError(f"{path.name}: encoder columns {missing} missing; found {sorted(cols)}")
    if unit is not None and f_unit is not None and unit != f_unit:
        raise ValueError(f"unit={unit!r} but {path.name} says {f_unit!r}")
    tach = {}
    for k in ("tacho", "tacho_g"):
        if k in cols:
            v = np.asarray(cols[k], dtype=float)
            tach[k] = v[np.isfinite(v)]
    t = np.asarray(cols["t"], dtype=float)
    keep = np.isfinite(t)  # rows only carrying tacho pulses
    return dict(t=t[keep], theta_p=np.asarray(cols["theta_p"], float)[keep],
                theta_g=np.asarray(cols["theta_g"], float)[keep], unit=unit or f_unit or "rad",
                **tach)
