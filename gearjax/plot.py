"""Figures. The only gearjax module that imports matplotlib.

Functions take results from the numerics and an optional ``ax``; they return the axes.
Axes are labelled with symbols and units: nondimensional by default (x̄ = x/b, τ = ω_n t),
μm and s when ``si=True`` and the model is given.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np

__all__ = ["time_trace", "sections", "phase_portrait", "spectrum", "motion", "identification",
           "verdict", "bifurcation", "basins", "fit", "branches", "dendrogram", "mesh_stiffness",
           "operating_map", "tolerance", "fatal_shocks", "run_up", "signature", "diagnosis"]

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
                ax.scatter(tau[sel], x[sel], s=3, color=colour, label=_CONTACT_NAMES[state],
                           zorder=2)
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
    mu, xlabel, ylabel = _state_si(micro, model, si)
    ax.scatter(mu[:, 0], mu[:, 1], s=2, color="0.45", label="micro section Σ_μ (every mesh)")
    if macro is not None:
        Ma, _, _ = _state_si(macro, model, si)
        ax.scatter(Ma[:, 0], Ma[:, 1], s=30, facecolor="none", edgecolor="tab:red", lw=1.2,
                   label="macro section Σ_M (every r meshes)")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.85)
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def _state_si(pts, model, si):
    pts = np.asarray(pts, dtype=float).reshape(-1, 2)
    if not si:
        return pts, "x̄", "x̄' = dx̄/dτ"
    if model is None:
        raise ValueError("si=True needs the model for the SI scales")
    c = model.to_si(x=pts[:, 0], xdot=pts[:, 1])
    return np.stack([np.asarray(c.x), np.asarray(c.xdot) * 1e-3], 1), "DTE x [μm]", "dx/dt [mm/s]"


def phase_portrait(traj, model=None, *, si: bool = False, ax=None, show_contact: bool = True):
    """x̄' against x̄ along a `gj.Trajectory`, coloured by contact state; the contact
    boundaries x̄ − e − δ = ±1 are not fixed lines when e or δ vary, so none are drawn."""
    ax = _ax(ax)
    pts, xl, yl = _state_si(np.stack([np.asarray(traj.x), np.asarray(traj.v)], 1), model, si)
    ax.plot(pts[:, 0], pts[:, 1], color="0.75", lw=0.6, zorder=1)
    if show_contact:
        c = np.asarray(traj.contact)
        for state, colour in _CONTACT_COLOURS.items():
            sel = c == state
            if np.any(sel):
                ax.scatter(pts[sel, 0], pts[sel, 1], s=2, color=colour, label=_CONTACT_NAMES[state],
                           zorder=2)
        ax.legend(loc="best", fontsize=7, markerscale=3, framealpha=0.85)
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    return ax


def spectrum(spec, *, ax=None, max_order: float = 3.0, shaft_marks: bool = True, floor=None,
             centres=None):
    """Amplitude spectrum (a `gj.Spectrum`) against mesh order, log amplitude; mesh
    harmonics marked, and ticks at the sidebands c ± k/Z_p, c ± k/Z_g (k ≤ 3) that pitch
    deviation puts around each centre c — the mesh harmonics 0, 1, 2, … by default; pass
    e.g. ``centres=np.arange(0, 3.01, 0.5)`` for a period-2 motion's half orders."""
    ax = _ax(ax)
    sel = (spec.order > 0) & (spec.order <= max_order)
    amp = spec.amplitude[sel]
    lo = floor if floor is not None else max(amp.max() * 1e-7, 1e-300)
    ax.semilogy(spec.order[sel], np.maximum(amp, lo), color="k", lw=0.7)
    for q in range(1, int(max_order) + 1):
        ax.axvline(q, color="0.6", lw=0.6, ls="--", zorder=0)
    if shaft_marks and spec.Zp and spec.Zg:
        # sidebands q ± k/Z (k = 1..3) around each mesh harmonic q, where pitch deviation puts them
        ymin, ymax = ax.get_ylim()
        for Z, colour, name, y in ((spec.Zp, "tab:blue", "pinion", ymin * 2.2),
                                   (spec.Zg, "tab:green", "gear", ymin * 1.3)):
            k = np.arange(1, 4) / Z
            cs = np.arange(0, int(max_order) + 1) if centres is None else np.asarray(centres, float)
            qs = np.concatenate([qq + np.concatenate([-k, k]) for qq in cs])
            qs = qs[(qs > 0) & (qs <= max_order)]
            ax.plot(qs, np.full_like(qs, y), "|", color=colour, ms=7,
                    label=f"centre ± k/{Z} ({name} shaft orders, k ≤ 3)")
        ax.set_ylim(ymin, ymax)
        ax.legend(loc="upper right", fontsize=7, frameon=False)
    ax.set_xlabel("frequency [mesh orders, ω / ω_m]")
    unit = "μm" if spec.units == "um" else "units of b"
    ax.set_ylabel(f"DTE amplitude [{unit}]")
    ax.set_xlim(0, max_order)
    return ax


def motion(mo, model=None, *, si: bool = False, ax=None, title: bool | str = True):
    """Σ_μ and Σ_M of a classified motion (a single `gj.Motion`, not a batch): the micro
    points coloured by cluster, the macro points as large open circles; the verdict in the
    title (``title=False`` for none, or a string)."""
    if mo.batched:
        raise ValueError("plot.motion draws one motion; index the batch first, e.g. motion[0]")
    ax = _ax(ax)
    pts, xl, yl = _state_si(mo.points, model, si)
    ids = np.asarray(mo.cluster_id).reshape(-1)
    if int(mo.micro_period) > 0:
        cmap = plt.get_cmap("tab10")
        for c in range(int(mo.n_clusters)):
            sel = ids == c
            ax.scatter(pts[sel, 0], pts[sel, 1], s=7, color=cmap(c % 10),
                       label=f"Σ_μ cluster {c + 1} ({int(np.atleast_1d(mo.cluster_sizes)[c])} pts)"
                       if c < 6 else None)
    else:
        ax.scatter(pts[:, 0], pts[:, 1], s=3, color="0.4", label="Σ_μ (every mesh)")
    Ma, _, _ = _state_si(mo.macro_points(), model, si)
    if mo.r > 1:
        ax.scatter(Ma[:, 0], Ma[:, 1], s=60, facecolor="none", edgecolor="k", lw=1.2,
                   label=f"Σ_M (every r = {mo.r} meshes)", zorder=3)
    else:  # Σ_M = Σ_μ: a light mark only, so the points stay visible
        ax.scatter(Ma[:, 0], Ma[:, 1], s=14, facecolor="none", edgecolor="k", lw=0.5,
                   label="Σ_M = Σ_μ (r = 1)", zorder=3)
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    ax.legend(loc="best", fontsize=7, framealpha=0.85)
    if title:
        ax.set_title(title if isinstance(title, str) else verdict(mo, multiline=True), fontsize=9)
    return ax


def verdict(mo, multiline: bool = False) -> str:
    """A one-line (or two-line) statement of a classified motion, for titles."""
    c = np.asarray(mo.contact)
    if int(mo.micro_period) > 0:
        sizes = [int(s) for s in np.atleast_1d(mo.cluster_sizes) if s > 0]
        sz = ", ".join(map(str, sizes[:6])) + (", …" if len(sizes) > 6 else "")
        head = (f"{mo.label}: p = {int(mo.micro_period)} meshes, n = {int(mo.macro_period)}, "
                f"r = {mo.r}, {int(mo.n_clusters)} cluster(s) [{sz}]")
    else:
        head = f"{mo.label} (no period up to {np.shape(mo.points)[-2] // 2} meshes), r = {mo.r}"
        if np.isfinite(float(mo.lyapunov)):
            head += f", λ_max = {float(mo.lyapunov):.3f} ± {float(mo.lyapunov_error):.3f} per τ"
    return head + ("\n" if multiline else "; ") + f"contact lost {c[1]:.0%}, back-side {c[2]:.0%}"


def identification(mo, traj=None, spec=None, model=None, *, si: bool = False,
                   max_order: float = 3.0):
    """The identification figure: Σ_μ against Σ_M with the verdict; with a trajectory, its
    phase portrait; with a spectrum, the DTE spectrum in mesh orders. Returns the figure."""
    panels = 1 + (traj is not None) + (spec is not None)
    fig, axs = plt.subplots(1, panels, figsize=(4.6 * panels, 3.9), constrained_layout=True,
                            squeeze=False)
    axs = axs[0]
    motion(mo, model, si=si, ax=axs[0], title=False)
    i = 1
    if traj is not None:
        phase_portrait(traj, model, si=si, ax=axs[i])
        axs[i].set_title("phase portrait", fontsize=9)
        i += 1
    if spec is not None:
        spectrum(spec, ax=axs[i], max_order=max_order)
        axs[i].set_title("DTE spectrum", fontsize=9)
    fig.suptitle(verdict(mo), fontsize=10)
    return fig


_LABEL_COLOURS = {"P-1": "tab:blue", "N-1": "tab:blue", "P-2": "tab:orange", "N-2": "tab:orange",
                  "P-3": "tab:green", "N-3": "tab:green", "P-4": "tab:purple", "N-4": "tab:purple",
                  "QP": "tab:olive", "chaos": "tab:red", "aperiodic": "0.5", "diverged": "k"}


def _state_variable(ds, variable):
    """``ds[variable]``, or the state coordinate of that name of a d-dimensional system's
    dataset (``y`` with a ``state`` coordinate: ``"x"``, ``"yp"``, … of the rotor–bearing
    pair); a ValueError naming what there is otherwise."""
    if variable in ds.data_vars:
        return ds[variable]
    if "y" in ds.data_vars and "state" in ds.coords and variable in list(ds["state"].values):
        return ds["y"].sel(state=variable)
    states = list(ds["state"].values) if "state" in ds.coords else []
    raise ValueError(f"variable {variable!r} is neither a variable of the dataset nor one of "
                     f"its states {states}")


def bifurcation(ds, *, ax=None, colour: str = "label", variable: str = "x", s: float = 1.0,
                title=None):
    """A bifurcation diagram from `gj.bifurcation` or `gj.sweep`: section points of
    ``variable`` (``"x"`` or ``"v"``) against the parameter. ``colour="label"`` colours by
    the classifier's label, ``"lyapunov"`` by λ_max (a d-dimensional system's state by its
    name, ``"x"``, ``"yp"``, …). Sweeps draw run-up (filled, blue) and
    run-down (open, red) so the branches and jumps can be told apart."""
    if ax is None:
        _, ax = plt.subplots(figsize=(7.5, 4), constrained_layout=True)
    param = ds.attrs["param"]
    p = np.asarray(ds[param].values)
    sec = "Σ_μ" if ds.attrs["scale"] == "micro" else "Σ_M"
    yl = {"x": f"x̄ on {sec}", "v": f"x̄' on {sec}"}.get(variable, f"{variable} on {sec}")
    var = _state_variable(ds, variable)
    if "direction" in ds.dims:
        for d, style in (("up", dict(color="tab:blue", marker=".", s=4 * s)),
                         ("down", dict(facecolor="none", edgecolor="tab:red", marker="o", s=9 * s,
                                       lw=0.5))):
            if d not in list(ds["direction"].values):
                continue
            vals = np.asarray(var.sel(direction=d).values)  # (P, S)
            pp = np.repeat(p[:, None], vals.shape[-1], axis=1)
            ax.scatter(pp.ravel(), vals.ravel(), label=f"run-{d}", **style)
        ax.legend(loc="best", fontsize=7, markerscale=2)
    else:
        vals = np.asarray(var.values)  # (P, B, S)
        pp = np.broadcast_to(p[:, None, None], vals.shape)
        if colour == "lyapunov":
            lam = np.broadcast_to(np.asarray(ds["lyapunov"].values)[..., None], vals.shape)
            sc = ax.scatter(pp.ravel(), vals.ravel(), c=lam.ravel(), s=s, cmap="coolwarm",
                            vmin=-0.15, vmax=0.15)
            plt.colorbar(sc, ax=ax, label="λ_max per unit τ")
        else:
            labels = np.broadcast_to(np.asarray(ds["label"].values)[..., None], vals.shape)
            for lab in sorted(set(labels.ravel().tolist())):
                sel = labels == lab
                ax.scatter(pp[sel], vals[sel], s=s, color=_LABEL_COLOURS.get(lab, "tab:brown"),
                           label=lab)
            ax.legend(loc="best", fontsize=7, markerscale=6, ncol=2)
    ax.set_xlabel(param)
    ax.set_ylabel(yl)
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def _pct(f):
    """A fraction as a percentage that stays readable for tiny basins."""
    p = 100 * float(f)
    return f"{p:.1f} %" if p >= 0.1 or p == 0 else f"{p:.2g} %"


def basins(ds, *, ax=None, title=None, points: bool = True):
    """A basin map from `gj.basins`: one colour per attractor (legend: index, label and
    basin fraction ± its error), diverged points grey, unresolved white, and each
    attractor's section points on Σ_M on top (black-edged markers in its colour)."""
    from matplotlib.colors import ListedColormap

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.8), constrained_layout=True)
    b = np.asarray(ds["basin"].values)
    xs, vs = np.asarray(ds["x"].values), np.asarray(ds["v"].values)
    A = int(ds.sizes.get("attractor", 0))
    palette = plt.get_cmap("tab10" if A <= 10 else "tab20")
    colours = ["white", "0.6"] + [palette(a % palette.N) for a in range(A)]
    cmap = ListedColormap(colours)
    dx, dv = xs[1] - xs[0], vs[1] - vs[0]
    ax.imshow(b + 2, origin="lower", cmap=cmap, vmin=-0.5, vmax=A + 1.5, interpolation="nearest",
              aspect="auto",
              extent=(xs[0] - dx / 2, xs[-1] + dx / 2, vs[0] - dv / 2, vs[-1] + dv / 2))
    from matplotlib.patches import Patch

    handles = []
    for a in range(A):
        f, e = float(ds["fraction"][a]), float(ds["fraction_error"][a])
        handles.append(Patch(color=colours[a + 2],
                             label=f"{a}: {ds['label'].values[a]}  {_pct(f)} ± {_pct(e)}"))
        if points:
            px, pv = np.asarray(ds["points_x"].values[a]), np.asarray(ds["points_v"].values[a])
            ok = np.isfinite(px)
            few = ok.sum() < 50
            # the attractor's own points lie in its own basin: white markers edged in its colour
            ax.scatter(px[ok], pv[ok], s=46 if few else 4, facecolor="white" if few else "k",
                       edgecolor=colours[a + 2] if few else "none", lw=2.0, zorder=3)
            if few:
                for xx, vv in zip(px[ok], pv[ok]):
                    ax.annotate(str(a), (xx, vv), xytext=(4, 4), textcoords="offset points",
                                fontsize=7, color="k", zorder=4)
    for val, name, col in ((-1, "diverged", "0.6"), (-2, "unresolved", "white")):
        n = float(np.mean(b == val))
        if n > 0:
            handles.append(Patch(facecolor=col, edgecolor="k", lw=0.3, label=f"{name}  {_pct(n)}"))
    ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.85)
    ax.set_xlim(xs[0] - dx / 2, xs[-1] + dx / 2)
    ax.set_ylim(vs[0] - dv / 2, vs[-1] + dv / 2)
    # the axis labels the system gave the dataset (a file saved before they were kept: the
    # coordinates' long names)
    ax.set_xlabel(ds["x"].attrs.get("label", ds["x"].attrs.get("long_name", "x")))
    ax.set_ylabel(ds["v"].attrs.get("label", ds["v"].attrs.get("long_name", "v")))
    if title is None:
        title = (f"basins ({ds.attrs.get('method')}, {ds.attrs.get('section')} section, "
                 f"r = {ds.attrs.get('r')}); S_b = "
                 f"{ds.attrs.get('basin_entropy', float('nan')):.3f}")
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def fit(result, truth=None, *, meshes: int | None = 24, fig=None):
    """The result of `gj.fit`: record against model (the first ``meshes`` meshes; None for
    all), the residual over the whole record, and the per-tooth pitch deviations with
    ±2σ error bars — with the true ones (gauge-fixed like the fit) when ``truth`` (a
    `GearPair`) is given. Fitted stiffness harmonics are listed in the deviation panel's
    title. Returns the figure."""
    r = result
    if fig is None:
        fig = plt.figure(figsize=(9.0, 7.2), constrained_layout=True)
    devs = [f for f in ("delta_p", "delta_g") if f in r.free]
    gs = fig.add_gridspec(3 if devs else 2, max(len(devs), 1))
    t_ms = np.asarray(r.t) * 1e3
    T_m = 2 * np.pi / r.pair.omega_m
    ax = fig.add_subplot(gs[0, :])
    sel = slice(None) if meshes is None else (np.asarray(r.t) - r.t[0]) < meshes * T_m
    ax.plot(t_ms[sel], np.asarray(r.record)[sel] * 1e6, ".", ms=2.5, color="0.35", label="record")
    ax.plot(t_ms[sel], np.asarray(r.model)[sel] * 1e6, "-", lw=1.0, color="C3",
            label="fitted model")
    ax.set_ylabel(("TE" if r.quantity == "te" else "DTE") + " [μm]")
    ax.set_xlabel("t [ms]")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"record and fit ({'all meshes' if meshes is None else f'first {meshes} meshes'})",
                 fontsize=9)
    ax = fig.add_subplot(gs[1, :])
    ax.plot(t_ms, np.asarray(r.residual) * 1e6, lw=0.5, color="C0")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel("record − model [μm]")
    ax.set_xlabel("t [ms]")
    ax.set_title(f"residual: s = {r.sigma * 1e6:.3g} μm, converged = {r.converged}, "
                 f"{r.iterations} iterations", fontsize=9)
    if devs:
        for c, f in enumerate(devs):
            deviations(r, f, truth=truth, ax=fig.add_subplot(gs[2, c]))
        kap = [n for n in r.table.index if n.startswith("stiffness_harmonics")]
        if kap:
            txt = ", ".join(f"κ{j + 1} = {r.table.loc[n, 'value']:.4f} ± {r.table.loc[n, 'se']:.1g}"
                            for j, n in enumerate(kap))
            fig.axes[-len(devs)].set_title(txt, fontsize=8, loc="left")
    return fig


def deviations(result, field: str = "delta_p", truth=None, *, ax=None):
    """The fitted pitch deviations of one gear (``field``: ``"delta_p"`` or ``"delta_g"``)
    of a `gj.Fit`, per tooth with ±2σ error bars, and the true ones of ``truth`` (a
    `GearPair`) shifted into the fit's gauge."""
    ax = _ax(ax)
    r = result
    shift = 0.0
    if truth is not None and r.gauge_field:
        shift = float(np.mean(getattr(truth, r.gauge_field)))
    val, se = r.value(field) * 1e6, r.se(field) * 1e6
    i = np.arange(len(val))
    ax.errorbar(i, val, yerr=2 * se, fmt="o", ms=3.5, color="C0", capsize=2, label="fitted ± 2σ")
    if truth is not None:
        ax.plot(i, (np.asarray(getattr(truth, field)) - shift) * 1e6, "x", color="C3", ms=6,
                label="true")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel(("pinion" if field == "delta_p" else "gear") + " tooth")
    ax.set_ylabel(f"{'δ_p' if field == 'delta_p' else 'δ_g'} [μm]")
    ax.legend(fontsize=7)
    return ax


def branches(*brs, ax=None, variable: str = "x", labels=None):
    """Branches from `gj.continue_orbit` / `gj.switch_branch` against their parameter: stable
    parts solid, unstable dashed, events marked (fold ▲, period doubling ●, Neimark–Sacker
    ◆, grazing ×, branch point ■). ``variable``: ``"x"`` (x̄ on the section), ``"v"`` or
    ``"amplitude"``."""
    import json

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.2), constrained_layout=True)
    marks = {"fold": "^", "period-doubling": "o", "neimark-sacker": "D", "grazing": "x",
             "branch-point": "s"}
    seen = set()
    for j, br in enumerate(brs):
        P = np.asarray(br["param"].values)
        if variable == "amplitude":
            Y = np.asarray(br["amplitude"].values)
        else:
            Y = np.asarray(br["y"].values)[:, 0 if variable == "x" else 1]
        st = np.asarray(br["stable"].values)
        col = f"C{j}"
        lab = labels[j] if labels else f"n = {br.attrs.get('n')}"
        for k in range(len(P) - 1):
            both = st[k] and st[k + 1]
            ax.plot(P[k:k + 2], Y[k:k + 2], "-" if both else "--", color=col,
                    lw=1.4 if both else 1.0,
                    label=lab if k == 0 else None)
        for e in json.loads(br.attrs.get("events", "[]")):
            if variable == "amplitude":
                yv = np.interp(e["param"], P[np.argsort(P)], Y[np.argsort(P)])
            else:
                yv = e["state"][0 if variable == "x" else 1]
            ax.plot(e["param"], yv, marks.get(e["type"], "*"), color="k", ms=6, mfc="none",
                    label=e["type"] if e["type"] not in seen else None)
            seen.add(e["type"])
    ax.set_xlabel(brs[0].attrs.get("param", "parameter"))
    ax.set_ylabel({"x": "x̄ on the section", "v": "x̄' on the section",
                   "amplitude": "DTE amplitude (units of b)"}[variable])
    ax.legend(fontsize=7)
    ax.set_title("branches: stable solid, unstable dashed", fontsize=9)
    return ax


def _directed(a, b):
    """max over the points of a of the distance to the nearest point of b."""
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
    return float(d.min(axis=1).max())


def dendrogram(track, *, branches=(), sweep=None, ax=None, variable: str = "amplitude",
               max_width: float = 6.0, title=None):
    """The attractors of `gj.track_attractors` against the parameter: one line per attractor
    (its identity across values), coloured by its label at each value, the line width
    growing with its basin fraction (a hairline: reached from seeds only); births ○ and
    deaths ×. ``variable``: ``"amplitude"`` (DTE half peak-to-peak, default), ``"x_mean"``,
    ``"x_min"`` or ``"x_max"`` (of the Σ_M points).

    ``branches``: results of `gj.continue_orbit` / `gj.switch_branch`, drawn thin black,
    solid where stable and dashed where unstable (their ``amplitude``; their section x̄ for
    the ``x_*`` variables). ``sweep``: a `gj.sweep` result whose jumps are drawn as arrows
    (run-up blue, run-down red) between the attractors the sweep leaves and lands on."""
    import json

    from matplotlib.collections import LineCollection

    allowed = ("amplitude", "x_mean", "x_min", "x_max")
    if variable not in allowed:
        raise ValueError(f"variable must be one of {list(allowed)}, got {variable!r}")
    if ax is None:
        _, ax = plt.subplots(figsize=(7.5, 4.4), constrained_layout=True)
    param = track.attrs["param"]
    P = np.asarray(track[param].values, float)
    Y = np.asarray(track[variable].values, float)
    F = np.asarray(track["fraction"].values, float)
    L = np.asarray(track["label"].values).astype(str)
    pres = np.asarray(track["present"].values, bool)
    seen: dict[str, str] = {}
    for g in range(pres.shape[1]):
        segs, cols, widths = [], [], []
        for i in range(len(P) - 1):
            if pres[i, g] and pres[i + 1, g]:
                segs.append([(P[i], Y[i, g]), (P[i + 1], Y[i + 1, g])])
                cols.append(_LABEL_COLOURS.get(L[i, g], "tab:brown"))
                widths.append(0.6 + (max_width - 0.6) * 0.5 * (F[i, g] + F[i + 1, g]))
                seen.setdefault(L[i, g], cols[-1])
        if segs:
            ax.add_collection(LineCollection(segs, colors=cols, linewidths=widths,
                                             capstyle="round"))
        alone = [i for i in np.nonzero(pres[:, g])[0].tolist()
                 if not (i > 0 and pres[i - 1, g]) and not (i + 1 < len(P) and pres[i + 1, g])]
        for i in alone:
            c = _LABEL_COLOURS.get(L[i, g], "tab:brown")
            ax.plot(P[i], Y[i, g], "o", color=c, ms=2 + max_width * F[i, g])
            seen.setdefault(L[i, g], c)
    first_b = first_d = True
    gi = {p: i for i, p in enumerate(P)}
    for e in json.loads(track.attrs.get("events", "[]")):
        if e["type"] not in ("birth", "death") or e["param"] not in gi:
            continue
        i, g = gi[e["param"]], e["attractor"]
        ax.plot(P[i], Y[i, g], "o" if e["type"] == "birth" else "x", color="k", ms=6,
                mfc="none", mew=1.0,
                label=("birth" if first_b else None) if e["type"] == "birth" else
                ("death" if first_d else None))
        first_b &= e["type"] != "birth"
        first_d &= e["type"] != "death"
    _draw_branches(ax, branches, variable, seen)
    if sweep is not None:
        _sweep_arrows(ax, track, sweep, variable)
    for lab, c in seen.items():
        if lab != "unstable":
            ax.plot([], [], "-", color=c, lw=3, label=lab)
    ax.autoscale_view()
    ax.set_xlabel(param)
    ax.set_ylabel({"amplitude": "DTE amplitude (units of b)", "x_mean": "mean x̄ on Σ_M",
                   "x_min": "min x̄ on Σ_M", "x_max": "max x̄ on Σ_M"}[variable])
    ax.legend(fontsize=7, loc="best")
    ax.set_title(title or "attractors: width ∝ basin fraction; ○ birth, × death", fontsize=9)
    return ax


def _draw_branches(ax, branches, variable, seen):
    """Continuation branches, thin black: solid where stable, dashed where unstable."""
    for k, br in enumerate(branches):
        bp = np.asarray(br["param"].values)
        by = (np.asarray(br["amplitude"].values) if variable == "amplitude"
              else np.asarray(br["y"].values)[:, 0])
        st = np.asarray(br["stable"].values)
        for j in range(len(bp) - 1):
            both = st[j] and st[j + 1]
            ax.plot(bp[j:j + 2], by[j:j + 2], "-" if both else "--", color="k",
                    lw=0.6 if both else 0.9,
                    label=("continuation: unstable" if not both and k == 0 and
                           "unstable" not in seen else None))
            if not both:
                seen["unstable"] = None


def _sweep_arrows(ax, track, sweep, variable):
    import json

    param = track.attrs["param"]
    P = np.asarray(track[param].values, float)
    Y = np.asarray(track[variable].values, float)
    pres = np.asarray(track["present"].values, bool)
    tx, tv = np.asarray(track["points_x"].values), np.asarray(track["points_v"].values)
    sv = np.asarray(sweep[sweep.attrs["param"]].values, float)

    def on(val, pts):
        """(y of the tracked attractor at the value nearest val closest to the sweep's
        points pts (S, 2)) or None."""
        i = int(np.argmin(np.abs(P - val)))
        best, gbest = np.inf, None
        for g in np.nonzero(pres[i])[0]:
            a = np.stack([tx[i, g], tv[i, g]], 1)
            a = a[np.isfinite(a).all(1)]
            if len(a) and len(pts):
                d = _directed(a, pts)
                if d < best:
                    best, gbest = d, g
        return None if gbest is None else Y[i, gbest]

    for d, colour in (("up", "tab:blue"), ("down", "tab:red")):
        if "direction" not in sweep.dims or d not in list(sweep["direction"].values):
            continue
        sx = np.asarray(sweep["x"].sel(direction=d).values)
        svv = np.asarray(sweep["v"].sel(direction=d).values)
        for k, pm in enumerate(json.loads(sweep.attrs.get(f"jumps_{d}", "[]"))):
            i = int(np.searchsorted(sv, pm)) - 1
            if not 0 <= i < len(sv) - 1:
                continue
            a, b = (i, i + 1) if d == "up" else (i + 1, i)
            pa = np.stack([sx[a], svv[a]], 1)
            pb = np.stack([sx[b], svv[b]], 1)
            ya = on(sv[a], pa[np.isfinite(pa).all(1)])
            yb = on(sv[b], pb[np.isfinite(pb).all(1)])
            if ya is None or yb is None or not np.isfinite(ya) or not np.isfinite(yb):
                continue
            ax.annotate("", xy=(pm, yb), xytext=(pm, ya),
                        arrowprops=dict(arrowstyle="->", color=colour, lw=1.3))
            if k == 0:
                ax.plot([], [], color=colour, lw=1.3, label=f"run-{d} jump")


def mesh_stiffness(geometry, *, n_harmonics=None, tol: float = 0.05, ax=None, samples: int = 1024):
    """The potential-energy mesh stiffness k(θ) of a `gj.GearGeometry` over one mesh cycle,
    its single- and double-pair zones shaded, and the truncated Fourier series the model
    uses over it (``n_harmonics``, or the fewest within ``tol`` RMS). Units: N/(mm·µm) per
    unit face width against the mesh cycle."""
    from ._core.geometry import mesh_stiffness_waveform, stiffness_harmonics

    t, k, pairs = mesh_stiffness_waveform(geometry, samples)
    k0, kappa, phi, err = stiffness_harmonics(t, k, n_harmonics, tol)
    ax = _ax(ax)
    scale = 1.0 / (geometry.face_width * 1e3 * 1e6)
    series = np.full(len(t), k0)
    for h, (a, p) in enumerate(zip(kappa, phi), start=1):
        series += k0 * a * np.cos(2 * np.pi * h * t + p)
    double = pairs == 2
    ax.fill_between(t, 0, 1, where=double, transform=ax.get_xaxis_transform(), color="0.9",
                    label="two pairs in contact")
    ax.plot(t, k * scale, color="k", lw=1.5, label="potential-energy method")
    ax.plot(t, series * scale, color="tab:red", lw=1.0,
            label=f"{len(kappa)} harmonics (RMS error {100 * err:.1f} %)")
    ax.axhline(k0 * scale, color="tab:blue", lw=0.8, ls="--", label="mean k0")
    ax.set_xlabel("mesh cycle (t / T_m, a new pair enters at 0)")
    ax.set_ylabel("mesh stiffness per width [N/(mm·µm)]")
    ax.set_xlim(0, 1)
    ax.legend(loc="upper right", fontsize=8)
    return ax


_PARAM_LABELS = {"Model": {"Omega": "Ω = ω_m / ω_n", "Fm": "load F̄_m = F_m / (k0 b)",
                           "zeta": "damping ratio ζ"},
                 "GearPair": {"omega_m": "mesh frequency ω_m [rad/s]",
                              "Fm": "mean mesh force F_m [N]", "zeta": "damping ratio ζ"}}


def _param_label(ds, name):
    import json

    try:
        kind = json.loads(ds.attrs["system"])["type"]
    except (KeyError, ValueError, TypeError):
        kind = ""
    return _PARAM_LABELS.get(kind, {}).get(name, name)


def operating_map(ds, *, ax=None, curves=(), title=None, colorbar: bool = True):
    """The safe-zone chart of a `gj.operating_map` result: the basin stability of the
    desired (smooth) motion as a filled contour over (p1, p2), the multi-stable regions
    hatched by their number of attractors (/ two, // three, xx four or more), chaos marked
    (red ×), points without a desired attractor marked (grey ·), and the safe region
    outlined (white). ``curves``: lines to overlay, each ``(p1_values, p2_values, label)``
    — the fold and period-doubling curves from `gj.continue_orbit`, for instance. Rows an
    interrupted run did not finish are left blank."""
    if ax is None:
        _, ax = plt.subplots(figsize=(7, 4.8), constrained_layout=True)
    p1, p2 = ds.attrs["p1"], ds.attrs["p2"]
    x, y = np.asarray(ds[p1].values, float), np.asarray(ds[p2].values, float)
    done = np.asarray(ds["computed"].values).T
    bs = np.where(done, np.asarray(ds["basin_stability"].values, float).T, np.nan)
    n = np.where(done, np.asarray(ds["n_attractors"].values, float).T, np.nan)
    X, Y = np.meshgrid(x, y)
    levels = np.linspace(0, 1, 11)
    if len(x) > 1 and len(y) > 1:
        cs = ax.contourf(X, Y, bs, levels=levels, cmap="viridis", vmin=0, vmax=1)
        if np.nanmax(n, initial=0) > 1:
            ax.contourf(X, Y, n, levels=[1.5, 2.5, 3.5, np.inf], colors="none",
                        hatches=["/", "//", "xx"])
        if np.any(ds["safe"].values):
            ax.contour(X, Y, np.where(done, ds["safe"].values.T, False).astype(float), levels=[0.5],
                       colors="white", linewidths=2)
    else:
        cs = ax.pcolormesh(X, Y, bs, cmap="viridis", vmin=0, vmax=1, shading="nearest")
        multi = n > 1
        ax.scatter(X[multi], Y[multi], marker="s", facecolors="none", edgecolors="k", s=30,
                   label="multi-stable")
    chaos = np.asarray(ds["chaos"].values).T & done
    if chaos.any():
        ax.scatter(X[chaos], Y[chaos], marker="x", color="tab:red", s=18, label="chaos")
    none = (np.asarray(ds["desired"].values).T < 0) & done
    if none.any():
        ax.scatter(X[none], Y[none], marker=".", color="0.6", s=6, label="no desired attractor")
    for cx, cy, lab in curves:
        ax.plot(cx, cy, lw=1.5, label=lab)
    if colorbar:
        plt.colorbar(cs, ax=ax, label="basin stability of the desired motion")
    ax.set_xlabel(_param_label(ds, p1))
    ax.set_ylabel(_param_label(ds, p2))
    th = ds.attrs.get("thresholds", "{}")
    ax.set_title(title if title is not None else f"safe zone (white outline): thresholds {th}",
                 fontsize=9)
    if chaos.any() or none.any() or len(curves) or not (len(x) > 1 and len(y) > 1):
        ax.legend(loc="upper right", fontsize=7, frameon=True)
    return ax


def tolerance(ds, *, point: int = 0, ax=None, title=None):
    """A `gj.tolerance_study` at one operating point: the mean basin stability of the
    smooth motion against the accuracy grade (± its standard error over the sets), every
    set's value (grey dots), the worst set (red ×) and the probability that the smooth
    period-1 motion is the only attractor (right axis, dashed)."""
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4), constrained_layout=True)
    grades = [str(g) for g in ds["grade"].values]
    x = np.arange(len(grades))
    bs = np.asarray(ds["basin_stability"].values[:, :, point], float)
    fin = np.asarray(ds["finished"].values)
    for i in range(len(grades)):
        ys = bs[i][fin[i]]
        dx = np.linspace(-0.15, 0.15, len(ys)) if len(ys) > 1 else np.zeros(len(ys))
        ax.scatter(x[i] + dx, ys, s=6, color="0.6", zorder=1)
    ax.errorbar(x, ds["mean_basin_stability"].values[:, point],
                yerr=np.nan_to_num(ds["mean_basin_stability_error"].values[:, point]), fmt="o-",
                color="tab:blue", capsize=3, label="mean over the sets ± SE", zorder=3)
    ax.scatter(x, ds["worst_basin_stability"].values[:, point], marker="x", color="tab:red",
               zorder=4, label="worst set")
    ax.set_xticks(x, grades)
    ax.set_xlabel("ISO 1328-1 accuracy class")
    ax.set_ylabel("basin stability of the smooth motion")
    ax.set_ylim(-0.03, 1.03)
    ax2 = ax.twinx()
    ax2.plot(x, ds["p_smooth_only"].values[:, point], "s--", color="tab:green", ms=4)
    ax2.set_ylabel("P(smooth period-1 is the only attractor)", color="tab:green")
    ax2.set_ylim(-0.03, 1.03)
    ax.legend(loc="upper right", fontsize=7, frameon=False)
    ax.set_title(title if title is not None else
                 f"{ds.sizes['set']} sets per class, {ds.attrs['n_ics']} states each", fontsize=9)
    return ax


def fatal_shocks(ds, *, basins=None, fig=None):
    """A `gj.shock_robustness` result: the smallest fatal shock against the mesh phase of the
    orbit (its minimum over the directions, solid; each direction, grey dots), and — with
    ``basins``, a `gj.basins` map of the same system — the minimal fatal shock drawn on the
    basin map as an arrow from the orbit's state at that phase (the map's states start at
    mesh ``basins.attrs["start"]``: the arrow is exact when that is the MFS phase modulo r).
    Returns the figure."""
    panels = 2 if basins is not None else 1
    if fig is None:
        fig = plt.figure(figsize=(6.2 * panels, 4.2), constrained_layout=True)
    axes = fig.subplots(1, panels, squeeze=False)[0]
    ax = axes[0]
    ph = np.asarray(ds["phase"].values)
    S = np.asarray(ds["shock"].values, float)
    E = np.asarray(ds["direction_vector"].values, float)
    if len(ph) == 1 and E.shape[1] == 2:  # one phase (r = 1, period 1): against the direction
        ang = np.degrees(np.arctan2(E[:, 1], E[:, 0])) % 360
        o = np.argsort(ang)
        ax.plot(ang[o], S[0, o], "o-", color="tab:red", ms=3,
                label="fatal shock along each direction (gaps: none up to max_shock)")
        ax.set_xlabel("direction in (x̄, x̄') (degrees from +x̄)")
    else:
        for j in range(S.shape[1]):
            ax.scatter(ph, S[:, j], s=5, color="0.65", zorder=1)
        with np.errstate(all="ignore"):
            best = np.where(np.isfinite(S).any(1),
                            np.nanmin(np.where(np.isfinite(S), S, np.inf), 1), np.nan)
        ax.plot(ph, best, "o-", color="tab:red", ms=4, zorder=2,
                label=f"smallest over {S.shape[1]} directions")
        ax.set_xlabel("mesh phase of the orbit (meshes)")
    ax.set_ylabel("smallest fatal shock (units of b)")
    ax.set_title(f"{ds.attrs['label']}: minimal fatal shock {ds.attrs['mfs']:.4g} at phase "
                 f"{ds.attrs['mfs_phase']}", fontsize=9)
    ax.legend(fontsize=7, frameon=False)
    if basins is not None:
        import json

        axb = axes[1]
        globals()["basins"](basins, ax=axb, points=True)
        k = int(ds.attrs["mfs_phase"])
        if k >= 0:
            y = ds["state"].values[list(ph).index(k)]
            e = np.asarray(json.loads(ds.attrs["mfs_direction"]), float)
            s = float(ds.attrs["mfs"])
            axb.annotate("", xy=(y[0] + s * e[0], y[1] + s * e[1]), xytext=(y[0], y[1]),
                         arrowprops=dict(arrowstyle="->", color="tab:red", lw=2))
            axb.plot([y[0]], [y[1]], "o", color="tab:red", ms=5)
            axb.set_title(f"minimal fatal shock from phase {k}: {ds.attrs['mfs_destination_label']}"
                          " reached", fontsize=9)
    return fig


def run_up(runs, *, sweep=None, ax=None, labels=None, title=None):
    """Run-ups (`gj.run_up` results, one or several: e.g. several rates) against the
    instantaneous mesh frequency: x̄ at every mesh start (Σ_μ) of each run, over the
    quasi-static `gj.sweep` (its section points, grey; its run-up direction when it has
    both) — where each run jumps, and how far beyond the quasi-static jump."""
    import json

    if ax is None:
        _, ax = plt.subplots(figsize=(7.5, 4.2), constrained_layout=True)
    runs = [runs] if hasattr(runs, "attrs") else list(runs)
    if sweep is not None:
        sw = sweep.sel(direction="up") if "direction" in sweep.dims else sweep
        p = sw.attrs["param"]
        xs = np.asarray(_state_variable(sw, "x").values)
        P = np.broadcast_to(np.asarray(sw[p].values)[:, None], xs.shape)
        ax.scatter(P.ravel(), xs.ravel(), s=14, facecolors="none", edgecolors="k", lw=0.6,
                   label="quasi-static sweep", zorder=10)
    for i, ds in enumerate(runs):
        lab = labels[i] if labels else f"rate {ds.attrs['rate']:.3g}"
        ax.scatter(ds["Omega"].values, ds["x"].values[:, 0], s=0.6, zorder=2 + i,
                   label=lab)
        for j in json.loads(ds.attrs["jumps"]):
            ax.axvline(j, color=f"C{i}", lw=0.8, ls="--")
    ax.set_xlabel("instantaneous Ω = ω_m / ω_n")
    ax.set_ylabel("x̄ at each mesh start (Σ_μ)")
    ax.legend(fontsize=7, markerscale=6, frameon=False)
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def signature(*sigs, labels=None, fig=None):
    """Cluster signatures (`gj.signature`) side by side: each signal's per-mesh section
    (every mesh, grey) and its period's averaged points coloured by cluster, titled with
    the label, p, r and the cluster sizes — a healthy and a damaged record, say, as the
    seed compares them. Returns the figure."""
    if not sigs:
        raise ValueError("signature: give at least one gj.Signature")
    n = len(sigs)
    if labels is None:
        labels = [s.source for s in sigs]
    if len(labels) != n:
        raise ValueError(f"labels: {len(labels)} labels for {n} signatures")
    if fig is None:
        fig = plt.figure(figsize=(3.6 * n, 3.4), constrained_layout=True)
    axes = fig.subplots(1, n, squeeze=False)[0]
    for ax, s, lab in zip(axes, sigs, labels):
        pts = np.asarray(s.points)
        ax.plot(pts[:, 0], pts[:, 1], ".", ms=1.5, color="0.7", label="every mesh")
        if s.orbit is not None:
            ids = np.asarray(s.cluster_id)
            sc = ax.scatter(s.orbit[:, 0], s.orbit[:, 1], c=ids % 10, cmap="tab10", vmin=0,
                            vmax=9, s=9, label=f"one period, averaged ({s.n_clusters} clusters)")
            sc.set_rasterized(True)
        sizes = [str(c) for c in s.cluster_sizes]
        shown = ", ".join(sizes if len(sizes) <= 6 else sizes[:5] + ["…"])
        ax.set_title(f"{lab}\n{s.label}: p = {s.micro_period}, r = {s.r}, c = {s.n_clusters} "
                     f"[{shown}]", fontsize=8)
        ax.set_xlabel(f"x̄ at phase {s.phase:g} of the mesh")
        ax.set_ylabel(f"x̄ {s.delay:g} mesh later" if s.coordinates == "delay"
                      else "x̄' (per unit τ)")
        ax.legend(fontsize=6, loc="best")
    return fig


def diagnosis(diag, *, fig=None):
    """A `gj.Diagnosis`: per tooth of each gear, the change against the unchanged teeth with
    ±2σ error bars, the significant teeth in red and labelled, and the band a change must
    leave to be flagged (Holm's first threshold, ±z* σ); the stiffness rows listed; the
    sentence as the title. Returns the figure."""
    from math import sqrt

    from scipy.special import erfcinv

    t = diag.table
    parts = [p for p in ("pinion tooth", "gear tooth") if np.any(t["part"] == p)]
    if fig is None:
        fig = plt.figure(figsize=(9.0, 2.9 * max(len(parts), 1) + 0.6), constrained_layout=True)
    axes = fig.subplots(max(len(parts), 1), 1, squeeze=False)[:, 0]
    zstar = sqrt(2) * float(erfcinv(diag.alpha / len(t)))  # Holm's first (Bonferroni) step
    for ax, part in zip(axes, parts):
        rows = t[t["part"] == part]
        i = rows["index"].to_numpy()
        ch, se = rows["change"].to_numpy() * 1e6, rows["se"].to_numpy() * 1e6
        sig = rows["significant"].to_numpy(bool)
        ax.fill_between(i, -zstar * se, zstar * se, step="mid", color="0.88",
                        label=f"not significant (|z| < {zstar:.2f})")
        ax.errorbar(i[~sig], ch[~sig], yerr=2 * se[~sig], fmt="o", ms=3, color="C0", capsize=2,
                    label="change ± 2σ")
        if np.any(sig):
            ax.errorbar(i[sig], ch[sig], yerr=2 * se[sig], fmt="o", ms=5, color="C3", capsize=2,
                        label="significant")
            for k, c in zip(i[sig], ch[sig]):
                ax.annotate(f"{part.split()[0]} {k}: {c:+.3g} μm", (k, c), xytext=(6, -3),
                            textcoords="offset points", fontsize=7, color="C3", va="top")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
        ax.set_xlabel(part)
        ax.set_ylabel("change [μm]")
        ax.legend(fontsize=7, loc="best")
    import textwrap

    other = t[~t["part"].isin(["pinion tooth", "gear tooth"])]
    if len(other):
        txt = "; ".join(f"{p} {k}: {c:+.3g} ± {s:.2g}{' (significant)' if g else ''}"
                        for p, k, c, s, g in zip(other["part"], other["index"], other["change"],
                                                 other["se"], other["significant"]))
        fig.supxlabel("\n".join(textwrap.wrap("changes of the other parameters: " + txt, 130)),
                      fontsize=7)
    fig.suptitle("\n".join(textwrap.wrap(diag.sentence, 110)), fontsize=9)
    return fig
