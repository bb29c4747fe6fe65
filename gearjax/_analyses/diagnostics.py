"""Diagnostics of a dense trajectory: amplitude spectrum of the DTE in mesh orders."""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["Spectrum", "spectrum", "shaft_orders"]


@dataclasses.dataclass(frozen=True)
class Spectrum:
    """One-sided amplitude spectrum of the DTE.

    - ``order``: frequency in mesh orders (1 = the mesh frequency ω_m; a pinion shaft order
      is 1/Z_p, a gear shaft order 1/Z_g), shape (F,).
    - ``amplitude``: amplitude of each cosine component, in the units of the signal (x̄, or
      μm when ``si=True``), so a pure A cos(2π q τ/T) shows A at order q (for a component on
      a bin; the Hann window spreads it over neighbouring bins).
    - ``n_meshes``, ``samples_per_mesh``: the record; the resolution is 1/n_meshes orders.
    - ``Zp``, ``Zg``: teeth (for the shaft-order marks), or 0 when unknown.
    - ``units``: ``"b"`` or ``"um"``.
    """

    order: np.ndarray
    amplitude: np.ndarray
    n_meshes: int
    samples_per_mesh: int
    Zp: int
    Zg: int
    units: str


def shaft_orders(Zp: int, Zg: int, max_order: float = 3.0):
    """Mesh orders of the pinion and gear shaft harmonics up to ``max_order``:
    (k / Z_p for k = 1, 2, …), (k / Z_g …)."""
    return (np.arange(1, int(max_order * Zp) + 1) / Zp, np.arange(1, int(max_order * Zg) + 1) / Zg)


def spectrum(traj, model=None, *, window: str | None = "hann", si: bool = False,
             detrend: bool = True) -> Spectrum:
    """Amplitude spectrum of the DTE of a `gj.Trajectory` (from `gj.simulate`), frequency
    axis in mesh orders.

    ``window``: ``"hann"`` (default, amplitude-corrected) or ``None`` (rectangular: exact
    amplitudes for components on a bin, i.e. at multiples of 1/n_meshes). Take n_meshes a
    multiple of lcm(Z_p, Z_g) (or of r) so that the shaft-order sidebands fall on bins.
    ``si=True`` (needs ``model``) gives amplitudes in μm. ``detrend`` removes the mean.
    """
    x = np.asarray(traj.x, dtype=float)
    mesh = np.asarray(traj.mesh)
    if x.ndim != 1 or x.size < 4:
        raise ValueError("spectrum needs one trajectory with at least 4 samples; got x of shape "
                         f"{x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("spectrum: the trajectory has non-finite samples (status "
                         f"{int(np.asarray(traj.status))}); nothing to analyse")
    n_meshes = int(mesh[-1] - mesh[0] + 1)
    spm = x.size // n_meshes
    if spm * n_meshes != x.size:
        raise ValueError("spectrum: samples are not a whole number per mesh")
    units = "b"
    if si:
        if model is None:
            raise ValueError("spectrum(si=True) needs the model for the SI scales")
        x = np.asarray(model.to_si(x=x).x)
        units = "um"
    if detrend:
        x = x - x.mean()
    N = x.size
    if window is None:
        w = np.ones(N)
    elif window == "hann":
        w = np.hanning(N + 1)[:-1]  # periodic Hann
    else:
        raise ValueError(f"window must be 'hann' or None, got {window!r}")
    X = np.fft.rfft(x * w)
    amp = np.abs(X) / w.sum()
    amp[1:] *= 2.0
    if N % 2 == 0:
        amp[-1] /= 2.0
    order = np.fft.rfftfreq(N, d=1.0 / spm)
    Zp = getattr(model, "Zp", 0) if model is not None else 0
    Zg = getattr(model, "Zg", 0) if model is not None else 0
    return Spectrum(order=order, amplitude=amp, n_meshes=n_meshes, samples_per_mesh=spm,
                    Zp=int(Zp), Zg=int(Zg), units=units)
