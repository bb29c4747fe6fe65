"""Figures. The only gearjax module that imports matplotlib.

Functions take results from the numerics and an optional ``ax``; they return the axes.
Axes are labelled with symbols and units: nondimensional by default (x̄ = x/b, τ = ω_n t),
μm and s when ``si=True`` and the model is given.
"""

from __future__ import annotations

import numpy as np

import matplotlib.pyplot as plt

__all__ = ["time_trace", "sections"]

_CONTACT_COLOURS = {1: "tab:blue", 0: "tab:orange", -1: "tab:red"}
_CONTACT_NAMES = {1: "forward contact", 0: "lost contact", -1: "back-side contact"}


def _ax(ax):
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 3.2), constrained_layout=True)
    return ax


def time_trace(traj, model=None, *, si: bool = False, ax=None, show_contact: bool = True):
    """DTE against time, the contact state shown as the line colour.

    ``traj`` is a `gj.Trajectory`. With ``si=True`` (needs ``model``) the axes are in μm and ms.
    """
    ax = _ax(ax)
    tau, x, c = np.asarray(traj.tau), np.asarray(traj.x), np.asarray(traj.contact)
    if si:
        if model is None:
            raise ValueError("time_trace(si=True) needs the model for the SI scales")
        conv = model.to_si(tau=tau, x=x)
        tau, x = np.asarray(conv.t) * 1e3, np.asarray(conv.x)
        xlabel, ylabel = "time t [ms]", "DTE x [μm]"
        lvl = float(model.b) * 1e6
    else:
        xlabel, ylabel, lvl = "nondimensional time τ = ω_n t", "DTE x̄ = x / b", 1.0
    ax.plot(tau, x, color="0.75", lw=0.8, zorder=1)
    if show_contact:
        for state, colour in _CONTACT_COLOURS.items():
            sel = c == state
            if np.any(sel):
                ax.scatter(tau[sel], x[sel], s=3, color=colour, label=_CONTACT_NAMES[state], zorder=2)
        ax.legend(loc="upper right", fontsize=7, markerscale=3, frameon=False)
    ax.axhline(lvl, color="k", lw=0.5, ls=":")
    ax.axhline(-lvl, color="k", lw=0.5, ls=":")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    return ax


def sections(micro, macro=None, model=None, *, si: bool = False, ax=None, title=None):
    """Micro-section points Σ_μ (small, grey) with macro-section points Σ_M (large, red).

    ``micro`` and ``macro`` are arrays of states (…, 2) in nondimensional units.
    """
    ax = _ax(ax)
    mu = np.asarray(micro).reshape(-1, 2)
    if si:
        if model is None:
            raise ValueError("sections(si=True) needs the model for the SI scales")
        c = model.to_si(x=mu[:, 0], xdot=mu[:, 1])
        mu = np.stack([np.asarray(c.x), np.asarray(c.xdot) * 1e-3], 1)
        xlabel, ylabel = "DTE x [μm]", "dx/dt [mm/s]"
    else:
        xlabel, ylabel = "x̄", "x̄' = dx̄/dτ"
    ax.scatter(mu[:, 0], mu[:, 1], s=2, color="0.45", label="micro section Σ_μ (every mesh)")
    if macro is not None:
        Ma = np.asarray(macro).reshape(-1, 2)
        if si:
            c = model.to_si(x=Ma[:, 0], xdot=Ma[:, 1])
            Ma = np.stack([np.asarray(c.x), np.asarray(c.xdot) * 1e-3], 1)
        ax.scatter(Ma[:, 0], Ma[:, 1], s=30, facecolor="none", edgecolor="tab:red", lw=1.2,
                   label="macro section Σ_M (every r meshes)")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.85)
    if title:
        ax.set_title(title, fontsize=9)
    return ax
