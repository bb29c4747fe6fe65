"""Measured transmission-error records (MODEL.md §5): the data side of identification.

`TERecord` holds samples of the dynamic transmission error x (``quantity="dte"``) or of
the encoder quantity R_bp θ_p − R_bg θ_g = x + e(t) (``quantity="te"``), in metres, at
uniformly spaced times t [s] with t = 0 at the start of mesh ``first_mesh``.
`load_record` reads CSV or NPZ files; `synthetic_record` makes test data from the exact
engine. Records as rigs produce them (two shaft encoders and a tacho) are turned into
records by `TERecord.from_encoders` / `TERecord.from_pulses` (order tracking, in
`encoders.py`).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

__all__ = ["TERecord", "load_record", "load_encoders", "synthetic_record"]

_UNITS = {"m": 1.0, "um": 1e-6}


@dataclasses.dataclass(frozen=True, init=False)
class TERecord:
    """A transmission-error record.

    - ``t``: sample times [s], uniformly spaced, t = 0 at the start of mesh ``first_mesh``.
    - ``values``: the samples in metres (converted from ``unit`` on construction).
    - ``quantity``: ``"dte"`` (x) or ``"te"`` (x + e(t)); ``omega_m``: mesh frequency [rad/s].
    - ``first_mesh``: the mesh index at t = 0 (``None``: unknown, to be found by the fit).
    - ``allow_missing``: NaN samples are missing samples (dropouts), carried as NaN and given
      no weight by `gj.fit`; without it a NaN is refused.
    - ``notes``: what was decided in making the record (order tracking, detrending,
      dropouts); ``speed_fluctuation``: the mesh frequency's peak deviation from its mean,
      relative (None when not measured); ``teeth`` (Zp, Zg) and ``base_radii`` (R_bp, R_bg)
      [m] when the record knows its pair (from encoders).
    """

    t: np.ndarray
    values: np.ndarray
    quantity: str
    omega_m: float
    first_mesh: int | None
    notes: tuple
    speed_fluctuation: float | None
    teeth: tuple | None
    base_radii: tuple | None

    def __init__(self, t, values, *, quantity: str = "dte", unit: str = "m", omega_m,
                 first_mesh: int | None = 0, allow_missing: bool = False, notes=(),
                 speed_fluctuation: float | None = None, teeth=None, base_radii=None):
        t = np.asarray(t, dtype=float)
        x = np.asarray(values, dtype=float)
        if t.ndim != 1 or x.ndim != 1:
            raise ValueError(f"t and values must be 1-d arrays, got shapes {t.shape} and {x.shape}")
        if len(t) != len(x):
            raise ValueError(f"t and values must have the same length, got {len(t)} and {len(x)}")
        if len(t) < 4:
            raise ValueError(f"a record needs at least 4 samples, got {len(t)}")
        if quantity not in ("dte", "te"):
            raise ValueError(f"quantity must be 'dte' or 'te', got {quantity!r}")
        if unit not in _UNITS:
            raise ValueError(f"unit must be one of {sorted(_UNITS)}, got {unit!r}")
        for name, arr in (("t", t), ("values", x)):
            bad = ~np.isfinite(arr)
            if name == "values" and allow_missing:
                bad = np.isinf(arr)
            if np.any(bad):
                i = int(np.argmax(bad))
                raise ValueError(f"{name} must be finite: sample {i} is {arr[i]!r}"
                                 + ("" if allow_missing or name == "t" else
                                    " (missing samples: allow_missing=True)"))
        dt = np.diff(t)
        if np.any(dt <= 0):
            i = int(np.argmax(dt <= 0))
            raise ValueError(f"t must be increasing: t[{i + 1}] = {t[i + 1]!r} <= "
                             f"t[{i}] = {t[i]!r}")
        h = (t[-1] - t[0]) / (len(t) - 1)
        dev = float(np.max(np.abs(dt - h)) / h)
        if dev > 1e-6:
            raise ValueError(f"t must be uniformly spaced: the steps deviate from their mean "
                             f"{h:.6g} s by up to {100 * dev:.3g} %; allowed: 1e-4 %")
        try:
            w = float(omega_m)
        except (TypeError, ValueError):
            raise ValueError(f"omega_m must be a number (rad/s), got {omega_m!r}") from None
        if not (math.isfinite(w) and w > 0):
            raise ValueError("omega_m must be a positive finite mesh frequency (rad/s), got "
                             f"{omega_m!r}")
        T_m = 2 * math.pi / w
        span = t[-1] - t[0] + h
        if span < 2 * T_m * (1 - 1e-9):
            raise ValueError(f"a record must cover at least two meshes (2 T_m = {2 * T_m:.6g} s at "
                             f"omega_m = {w:.6g} rad/s), got {span:.6g} s")
        if first_mesh is not None:
            if isinstance(first_mesh, bool) or int(first_mesh) != first_mesh or first_mesh < 0:
                raise ValueError(f"first_mesh must be None (unknown) or an integer >= 0, "
                                 f"got {first_mesh!r}")
            first_mesh = int(first_mesh)
        if allow_missing and np.sum(np.isfinite(x)) * h < 2 * T_m * (1 - 1e-9):
            raise ValueError(f"a record must hold at least two meshes of samples that are not "
                             f"missing; it has {int(np.sum(np.isfinite(x)))} samples "
                             f"({np.sum(np.isfinite(x)) * h / T_m:.3g} meshes)")
        if teeth is not None:
            teeth = tuple(int(z) for z in teeth)
            if len(teeth) != 2 or min(teeth) < 1:
                raise ValueError(f"teeth must be (Zp, Zg), got {teeth!r}")
        if base_radii is not None:
            base_radii = tuple(float(rb) for rb in base_radii)
            if len(base_radii) != 2 or not all(math.isfinite(rb) and rb > 0 for rb in base_radii):
                raise ValueError(f"base_radii must be two positive radii (m), got {base_radii!r}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "values", x * _UNITS[unit])
        object.__setattr__(self, "quantity", quantity)
        object.__setattr__(self, "omega_m", w)
        object.__setattr__(self, "first_mesh", first_mesh)
        object.__setattr__(self, "notes", tuple(str(n) for n in notes))
        object.__setattr__(self, "speed_fluctuation",
                           None if speed_fluctuation is None else float(speed_fluctuation))
        object.__setattr__(self, "teeth", teeth)
        object.__setattr__(self, "base_radii", base_radii)

    @property
    def missing(self) -> int:
        """Samples missing (NaN: dropouts)."""
        return int(np.sum(np.isnan(self.values)))

    def _meta(self):
        return dict(notes=self.notes, speed_fluctuation=self.speed_fluctuation, teeth=self.teeth,
                    base_radii=self.base_radii, allow_missing=self.missing > 0)

    @classmethod
    def from_encoders(cls, t, theta_p, theta_g, *, base_radii, teeth, tacho=None, tacho_g=None,
                      unit: str = "rad", samples_per_mesh: int | None = None,
                      detrend: str | None = "linear", first_mesh: int | None = None,
                      ratio_tol: float = 1e-3) -> "TERecord":
        """A TE record from two shaft encoders sampled at times ``t``: order tracking onto the
        pinion's mesh angle.

        **Arguments:**
        - ``t`` [s]: sample times, increasing (not necessarily uniform; a step longer than 1.5
          times the median step is a dropout). ``theta_p``, ``theta_g``: the shafts' angles
          (unwrapped) in ``unit`` (``"rad"``, ``"deg"`` or ``"rev"``); NaN marks a dropout.
          Each angle must turn one way (its sign is taken as the rotation sense).
        - ``base_radii`` (R_bp, R_bg) [m] and ``teeth`` (Zp, Zg): their ratio must be Zp/Zg
          within ``ratio_tol``, as must the ratio of the angles turned.
        - ``tacho``: times [s] of a once-per-revolution pulse of the pinion, marking the start
          of pinion tooth 0's mesh; ``tacho_g``: the same for the gear's tooth 0. With both the
          record's mesh index is known (``first_mesh``); with the pinion's alone the gear's
          alignment is not (``first_mesh = None``, which `gj.fit` searches when one gear's
          deviations are known); with none, mesh boundaries start at the first sample's
          pinion angle (a fit then misplaces them: give a tacho).
        - ``samples_per_mesh``: of the resampled record (default: the original density).
        - ``detrend``: ``"linear"`` (remove a line in the pinion angle: a slow drift or a scale
          error of an encoder), ``"mean"`` (the offset only) or ``None``. The TE's absolute
          zero is unknown in any case (MODEL.md §7): a fit carries the offset in the pinion
          deviations' mean, and `gj.diagnose` measures changes against unchanged teeth.
        - ``first_mesh``: overrides the mesh index of the record's first mesh.

        TE = R_bp θ_p − R_bg θ_g is resampled by cubic splines (never across a dropout) to a
        whole number of samples per mesh of the phase φ = Z_p θ_p; the record's time base is
        φ / ω̄_m with ω̄_m the mean mesh frequency. Every decision is in ``notes``; bad input
        (angles turning back, times going backwards, ratios or tachos inconsistent with the
        tooth counts) is refused with the value named. See docs/diagnosis.md.

        **Returns:** a `TERecord` (``quantity="te"``) with ``notes``, ``speed_fluctuation``,
        ``teeth`` and ``base_radii``; missing samples NaN."""
        from .encoders import order_track

        return cls(**order_track(t, theta_p, theta_g, base_radii=base_radii, teeth=teeth,
                                 tacho=tacho, tacho_g=tacho_g, unit=unit,
                                 samples_per_mesh=samples_per_mesh, detrend=detrend,
                                 first_mesh=first_mesh, ratio_tol=ratio_tol))

    @classmethod
    def from_pulses(cls, pulses_p, pulses_g, *, lines, base_radii, teeth, tacho=None,
                    tacho_g=None, samples_per_mesh: int | None = None,
                    detrend: str | None = "linear", first_mesh: int | None = None,
                    ratio_tol: float = 1e-3) -> "TERecord":
        """A TE record from encoder pulse times (``lines`` = (N_p, N_g) pulses per revolution):
        the pinion's angle is 2π n / N_p at its n-th pulse, the gear's angle at those times is
        interpolated from its own pulses (the elapsed-time method, monotone cubic), then
        `from_encoders`. A missed pulse (an interval 1.7 times its neighbours', which would
        slip the angle count by a line) is refused, naming the pulse."""
        from .encoders import order_track, pulses_to_angles

        tp, thp, thg, note = pulses_to_angles(pulses_p, pulses_g, lines)
        kw = order_track(tp, thp, thg, base_radii=base_radii, teeth=teeth, tacho=tacho,
                         tacho_g=tacho_g, unit="rad", samples_per_mesh=samples_per_mesh,
                         detrend=detrend, first_mesh=first_mesh, ratio_tol=ratio_tol)
        kw["notes"] = [note] + list(kw["notes"])
        return cls(**kw)

    @property
    def dt(self) -> float:
        """Sample spacing [s]."""
        return float((self.t[-1] - self.t[0]) / (len(self.t) - 1))

    @property
    def mesh_period(self) -> float:
        """T_m = 2π / ω_m [s]."""
        return 2 * math.pi / self.omega_m

    @property
    def samples_per_mesh(self) -> float:
        return self.mesh_period / self.dt

    @property
    def n_meshes(self) -> float:
        """Meshes covered by the record."""
        return (self.t[-1] - self.t[0] + self.dt) / self.mesh_period

    def __len__(self):
        return len(self.t)

    def resample(self, samples_per_mesh: int) -> "TERecord":
        """The record on a new uniform time base with an integer number of samples per mesh
        (what `gj.fit` needs), by cubic-spline interpolation; the new times start at the first
        mesh start at or after t[0] and stay inside the record. Interpolation smooths the
        noise a little and cannot restore content above the original Nyquist frequency;
        missing samples stay missing (no interpolation across a dropout)."""
        from .._core import validate as _validate

        n = _validate.count("samples_per_mesh", samples_per_mesh, 2)
        T = self.mesh_period
        k0 = math.ceil(self.t[0] / T - 1e-9)
        h = T / n
        count = int(math.floor((self.t[-1] - k0 * T) / h + 1e-9)) + 1
        t_new = k0 * T + h * np.arange(count)
        from .encoders import interpolate_runs

        vals = interpolate_runs(self.t, self.values, t_new)
        return TERecord(t_new, vals, quantity=self.quantity, unit="m", omega_m=self.omega_m,
                        first_mesh=self.first_mesh, **self._meta())


def load_record(path, *, omega_m, quantity: str | None = None, unit: str | None = None,
                first_mesh: int | None = 0) -> TERecord:
    """Read a record from CSV or NPZ.

    - CSV: a header naming the columns, ``t`` in seconds and ``dte`` or ``te``; the unit of
      the samples in the header (``dte[um]``, ``te[m]``) or as ``unit``; ``#`` lines are
      comments.
    - NPZ: arrays ``t`` and ``dte`` or ``te``; optional scalars ``unit`` (str),
      ``omega_m``, ``first_mesh``. Read with ``allow_pickle=False``.

    Arguments given here override what the file says; a conflict is refused.
    """
    path = Path(path)
    if not path.exists():
        raise ValueError(f"path {str(path)!r} does not exist")
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            keys = set(z.files)
            q = [k for k in ("dte", "te") if k in keys]
            if "t" not in keys or len(q) != 1:
                raise ValueError(f"{path.name}: an NPZ record needs arrays 't' and one of 'dte', "
                                 f"'te'; found {sorted(keys)}")
            t, vals = z["t"], z[q[0]]
            f_unit = str(z["unit"]) if "unit" in keys else None
        f_q = q[0]
    elif path.suffix in (".csv", ".txt"):
        lines = [ln for ln in path.read_text().splitlines()
                 if ln.strip() and not ln.startswith("#")]
        if not lines:
            raise ValueError(f"{path.name}: empty file")
        header = [h.strip().lower() for h in lines[0].split(",")]
        names = [h.split("[")[0].strip() for h in header]
        if "t" not in names or sum(n in ("dte", "te") for n in names) != 1:
            raise ValueError(f"{path.name}: the header must name a column 't' and one of 'dte', "
                             f"'te'; got {lines[0]!r}")
        it = names.index("t")
        iv = next(i for i, n in enumerate(names) if n in ("dte", "te"))
        f_q = names[iv]
        f_unit = header[iv].split("[")[1].rstrip("]").strip() if "[" in header[iv] else None
        if f_unit == "μm":
            f_unit = "um"
        try:
            data = np.array([[float(c) for c in ln.split(",")] for ln in lines[1:]])
        except ValueError as exc:
            raise ValueError(f"{path.name}: a data row is not numeric ({exc})") from None
        if data.ndim != 2 or data.shape[0] < 1 or data.shape[1] != len(names):
            raise ValueError(f"{path.name}: rows must have {len(names)} comma-separated numbers")
        t, vals = data[:, it], data[:, iv]
    else:
        raise ValueError(f"path must be a .csv or .npz file, got {path.name!r}")
    if quantity is not None and quantity != f_q:
        raise ValueError(f"quantity={quantity!r} but {path.name} holds {f_q!r}")
    if unit is not None and f_unit is not None and unit != f_unit:
        raise ValueError(f"unit={unit!r} but {path.name} says {f_unit!r}")
    return TERecord(t, vals, quantity=f_q, unit=unit or f_unit or "m", omega_m=omega_m,
                    first_mesh=first_mesh)


def load_encoders(path, *, base_radii, teeth, unit: str | None = None, **kwargs) -> TERecord:
    """A record from a file of encoder columns, through `TERecord.from_encoders`.

    - CSV: a header naming ``t`` [s], ``theta_p`` and ``theta_g`` (the angle unit in the
      header, ``theta_p[deg]``, or as ``unit``), optional ``tacho`` and ``tacho_g`` columns of
      pulse times (blank or NaN after the last pulse); ``#`` lines are comments; an empty
      angle cell is a dropout.
    - NPZ: arrays ``t``, ``theta_p``, ``theta_g``, optional ``tacho``, ``tacho_g`` and a
      string ``unit``. Read with ``allow_pickle=False``.

    Other keyword arguments (``samples_per_mesh``, ``detrend``, …) go to `from_encoders`.
    """
    from .encoders import read_encoder_columns

    cols = read_encoder_columns(path, unit)
    return TERecord.from_encoders(cols.pop("t"), cols.pop("theta_p"), cols.pop("theta_g"),
                                  base_radii=base_radii, teeth=teeth, **cols, **kwargs)


def synthetic_record(pair, y0, n_meshes: int, samples_per_mesh: int = 32, *, noise: float = 0.0,
                     seed: int = 0, quantity: str = "dte", start: int = 0) -> TERecord:
    """A record from the exact engine: ``pair`` (a `gj.GearPair`) simulated from the
    nondimensional state ``y0`` at the start of mesh ``start`` over ``n_meshes`` meshes,
    ``samples_per_mesh`` samples each, plus Gaussian noise of standard deviation ``noise``
    [m]. ``quantity="te"`` adds the static transmission error e(t)."""
    from .._core.engine import OK, simulate
    from .._core.gearpair import GearPair

    if not isinstance(pair, GearPair):
        raise TypeError(f"pair must be a gj.GearPair, got {type(pair).__name__}")
    if quantity not in ("dte", "te"):
        raise ValueError(f"quantity must be 'dte' or 'te', got {quantity!r}")
    if not (isinstance(noise, (int, float)) and math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be a standard deviation >= 0 (m), got {noise!r}")
    m = pair.nondim()
    tr = simulate(m, np.asarray(y0, dtype=float), int(n_meshes), int(samples_per_mesh), start)
    if int(tr.status) != OK:
        raise ValueError("the simulated trajectory failed (diverged or non-finite); "
                         "choose another y0 or pair")
    tau = np.asarray(tr.tau) - float(start) * float(m.T)
    x = np.asarray(tr.x)
    if quantity == "te":
        s = np.asarray(tr.tau) - np.asarray(tr.mesh) * float(m.T)  # time since the mesh began
        x = x + np.asarray(m.te(s))
    t = tau / float(m.omega_n)
    vals = x * float(m.b)
    if noise > 0:
        vals = vals + np.random.default_rng(seed).normal(0.0, noise, len(vals))
    return TERecord(t, vals, quantity=quantity, unit="m", omega_m=pair.omega_m,
                    first_mesh=int(start))
