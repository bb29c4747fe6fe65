"""``gearjax demo``: the phenomena the tool exists for, in about a minute and a half.

Six results, each saved, drawn and stated in one sentence of ``summary.txt``:

1. *Neighbouring periodic motion on both sections* — the chosen preset (default
   ``neighboring_p2``: N-2, two clusters of 21 points on Σ_μ, two points on Σ_M).
2. *A jump and hysteresis* — run-up and run-down sweeps over Ω of the showcase case.
3. *Coexisting attractors* — the basin map of the showcase case where a smooth N-1 and a
   contact-losing N-2 coexist (Ω = 1.7).
4. *The dendrogram* — the showcase's attractors tracked over the sweep's values, with the
   sweep's jumps as arrows.
5. *Identification* — a damaged tooth and the stiffness harmonics fitted to one
   combination cycle of a synthetic, noisy DTE record.
6. The DTE time trace and spectrum of the chosen preset's motion.

The showcase case of 2–4 is ``neighboring_p2`` (the seed pair in principal parametric
resonance with a 1 μm one-per-revolution pinion deviation, r = 21) whatever ``--preset``
says: the preset chooses the case of 1 and 6 (``--preset seed`` gives the seed table's
case, r = 546).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import NamedTuple

SHOWCASE = "neighboring_p2"
SWEEP_RANGE = (1.1, 2.3)  # Ω: both jumps of the showcase (fold ≈ 1.23, doubling ≈ 1.88) inside
BASIN_OMEGA = 1.7  # where the N-1 and the N-2 coexist


def _fit_example():
    """The identification example of the demo and notebooks/identification.ipynb: a 19/21
    pair with pinion tooth 7 damaged (8 μm) and 1 μm random errors elsewhere, one
    combination cycle of DTE at 16 samples per mesh with 0.2 μm noise; the template knows
    nothing of the deviations and half the stiffness fluctuation."""
    import numpy as np

    import gearjax as gj

    Zp, Zg = 19, 21
    truth = gj.GearPair(Zp=Zp, Zg=Zg, Fm=2000.0, omega_m=8000.0, stiffness_harmonics=(0.25, 0.1),
                        stiffness_phases=(0.3, -1.0), te_harmonics=(1e-6,), te_phases=(0.5,),
                        delta_p=gj.pitch.random(Zp, 1e-6, seed=1)
                        + gj.pitch.damaged_tooth(Zp, 7, 8e-6),
                        delta_g=gj.pitch.random(Zg, 1e-6, seed=2))
    m = truth.nondim()
    full = gj.synthetic_record(truth, [float(m.Fm) + 1.0, 0.0], 60 + truth.r, 16, noise=0.2e-6,
                               seed=3)
    i = 60 * 16  # the record starts at mesh 60, after the start-up transient
    record = gj.TERecord(full.t[i:] - full.t[i], full.values[i:], omega_m=full.omega_m,
                         first_mesh=60)
    template = truth.replace(stiffness_harmonics=(0.125, 0.0), stiffness_phases=(0.0, 0.0),
                             delta_p=np.zeros(Zp), delta_g=np.zeros(Zg))
    return truth, record, template


class _Background:
    """``fn()`` in a background thread (`_background`: the command line abandons it cleanly
    on an error or Ctrl-C); ``result()`` waits for it and re-raises its error."""

    def __init__(self, fn):
        from .._core import background as _background

        self._out = None
        self._err = None

        def work():
            try:
                self._out = fn()
            except BaseException as exc:  # noqa: BLE001 — handed to result()
                self._err = exc

        self._thread = _background.start(work, "gearjax-demo-fit")

    def result(self):
        self._thread.join()
        if self._err is not None:
            raise self._err
        return self._out


def _intervals(text):
    return [tuple(map(float, iv)) for iv in json.loads(text)]


def _jumps(sw, direction):
    """(Ω where the jump is reported, label before, label after) of one sweep direction; the
    labels are the nearest settled (non-``aperiodic``) ones on either side, since the values
    next to a bifurcation are often still converging."""
    import numpy as np

    p = np.asarray(sw[sw.attrs["param"]].values)
    lab = np.asarray(sw["label"].sel(direction=direction).values).astype(str)

    def settled(idx):
        for i in idx:
            if lab[i] not in ("aperiodic", ""):
                return lab[i]
        return lab[idx[0]] if len(idx) else "?"

    out = []
    for w in json.loads(sw.attrs[f"jumps_{direction}"]):
        below = [i for i in range(len(p) - 1, -1, -1) if p[i] < w]
        above = [i for i in range(len(p)) if p[i] > w]
        lo, hi = settled(below), settled(above)
        out.append((float(w), lo, hi) if direction == "up" else (float(w), hi, lo))
    return out


def _sweep_sentence(sw):
    ups, downs = _jumps(sw, "up"), _jumps(sw, "down")
    hyst = _intervals(sw.attrs["hysteresis"])
    lo, hi = float(sw[sw.attrs["param"]].values[0]), float(sw[sw.attrs["param"]].values[-1])
    parts = [f"Jump and hysteresis: sweeping Ω from {lo:g} to {hi:g} and back (each value starting "
             f"from the previous end state),"]
    if ups:
        parts.append("the run-up jumps "
                     + ", ".join(f"{a} → {b} at Ω ≈ {w:.3g}" for w, a, b in ups))
    else:
        parts.append("the run-up never jumps")
    if downs:
        parts.append("and the run-down "
                     + ", ".join(f"{a} → {b} at Ω ≈ {w:.3g}" for w, a, b in downs))
    else:
        parts.append("and the run-down never jumps")
    wide = [iv for iv in hyst if iv[1] > iv[0]]
    if wide:
        main = max(wide, key=lambda iv: iv[1] - iv[0])
        tail = (f"; in between, Ω ∈ [{main[0]:.3g}, {main[1]:.3g}], the motion depends on the "
                f"direction of the sweep (hysteresis)")
    else:
        tail = "; the branches agree everywhere (no hysteresis)"
    return " ".join(parts) + tail + "."


def _basin_sentence(bds):
    import numpy as np

    A = bds.sizes["attractor"]
    f = np.asarray(bds["fraction"].values)
    lost = np.asarray(bds["contact_lost"].values) if "contact_lost" in bds else np.full(A, np.nan)
    order = np.argsort(-f)
    items = []
    for a in order:
        what = (f" (contact lost {lost[a]:.0%} of the time)" if np.isfinite(lost[a]) else "")
        items.append(f"{100 * f[a]:.3g} % on {bds['label'].values[a]}{what}")
    return (f"Coexisting attractors: at Ω = {float(bds.attrs.get('Omega', BASIN_OMEGA)):g} the "
            f"{bds.sizes['v'] * bds.sizes['x']} start states of the grid settle "
            + ", ".join(items) + "; which one a gear pair ends on depends on where a disturbance "
            f"leaves it (basin entropy {float(bds.attrs.get('basin_entropy', float('nan'))):.2f}).")


def _dendrogram_sentence(tr):
    import numpy as np

    events = json.loads(tr.attrs["events"])
    p = np.asarray(tr[tr.attrs["param"]].values)
    n_alive = np.asarray(tr["present"].values).sum(1)
    said = []
    for e in events:
        if e["type"] in ("birth", "death"):
            other = e.get("previous", e.get("next"))
            a, b = sorted((other, e["param"]))
            said.append(f"{e['label']} #{e['attractor']} "
                        f"{'born' if e['type'] == 'birth' else 'dies'} between Ω = {a:.3g} and "
                        f"{b:.3g}")
    k = int(n_alive.max())
    where = p[n_alive == k]
    return (f"Dendrogram: tracking the attractors over Ω {p[0]:g}–{p[-1]:g} ("
            f"{tr.sizes['ic']} states per value plus seeds) shows "
            + ("; ".join(said) if said else "no births or deaths")
            + f"; up to {k} attractors coexist (Ω {where.min():.3g}–{where.max():.3g}).")


class _Case(NamedTuple):
    """The chosen preset's case: its pair and model, the start state, the meshes simulated."""

    preset: str
    pair: object
    model: object
    y0: object
    n_trans: int
    n_keep: int


class _Report:
    """What the stages leave for the summary: files written, sentences, seconds per stage."""

    def __init__(self):
        self.names, self.sentences, self.times = [], [], {}

    def add(self, stage, t, files, sentence):
        """Stage ``stage``, begun at ``t``, wrote ``files`` and found ``sentence``."""
        self.names += files
        self.sentences.append(sentence)
        self.times[stage] = round(time.perf_counter() - t, 1)
        print(f"  {stage}: {self.times[stage]:.1f} s", flush=True)


def run(args) -> int:
    """``gearjax demo``: the six results, the overview figure and the summary in ``args.out``."""
    import matplotlib

    matplotlib.use("Agg")
    import numpy as np

    import gearjax as gj

    _check_options(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    report = _Report()
    case = _case(args)
    show = gj.presets.get(SHOWCASE).nondim()
    values = np.linspace(*SWEEP_RANGE, int(args.sweep_points)) if args.sweep_points > 0 else None
    print(f"gearjax demo → {out}/: preset {args.preset!r} (r = {case.model.r}, "
          f"Ω = {float(case.model.Omega):.4g}), showcase {SHOWCASE!r} (r = {show.r})", flush=True)

    # 5 (started first): the identification runs in a thread while the rest computes; it
    # is mostly compilation, which leaves the GIL to the main thread
    fit_job = None
    if args.fit and not getattr(args, "sequential", False):
        # a daemon thread: Ctrl-C or an error ends the demo at once
        fit_job = _Background(_identify)

    mo, traj = _sections(report, out, case)
    sw = _sweep(report, out, show, values) if values is not None else None
    bds = _basin_map(report, out, show, int(args.basin_points)) if args.basin_points > 0 else None
    tr = None
    if args.dendrogram_ics > 0 and values is not None:
        tr = _dendrogram(report, out, show, values, int(args.dendrogram_ics), sw)
    res = truth = None
    if args.fit:
        truth, res = _identification(report, out, fit_job)

    _overview(out / "demo.png", args.preset, case.pair, case.model, mo, traj, sw, bds, tr, res,
              truth)
    report.names.insert(0, "demo.png")
    wall = time.perf_counter() - t0
    summary = _summary(case, mo, sw, bds, tr, res, report, wall)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    text = _summary_text(case, mo, report, wall)
    (out / "summary.txt").write_text(text)
    print(text)
    print("wrote " + ", ".join(str(out / n)
                               for n in report.names + ["summary.txt", "summary.json"]))
    return 0


def _check_options(args):
    """The counts of ``args`` in range, or a ValueError naming the first that is not."""
    for name, low, what in (("cycles", 1, ">= 1"), ("transient_cycles", 0, ">= 0"),
                            ("sweep_points", 0, "0 (none) or >= 2"),
                            ("basin_points", 0, "0 (none) or >= 2"),
                            ("dendrogram_ics", 0, ">= 0")):
        v = getattr(args, name)
        if v is None and name == "transient_cycles":
            continue
        if v < low or (what.startswith("0 (none)") and v == 1):
            raise ValueError(f"--{name.replace('_', '-')} must be {what}, got {v}")


def _case(args):
    """The `_Case` of ``--preset``, ``--cycles`` and ``--transient-cycles``."""
    import jax.numpy as jnp

    import gearjax as gj

    pair = gj.presets.get(args.preset)
    model = pair.nondim()
    r = model.r
    y0 = jnp.asarray(gj.presets.initial_state(pair))
    tc = args.transient_cycles if args.transient_cycles is not None else max(2, -(-300 // r))
    return _Case(args.preset, pair, model, y0, tc * r, max(args.cycles * r, 2 * r))


def _identify():
    """The identification example fitted: (true pair, fit result, seconds it took)."""
    import gearjax as gj

    t = time.perf_counter()
    truth, record, template = _fit_example()
    return truth, gj.fit(record, template, initial="template"), time.perf_counter() - t


def _sections(report, out, case):
    """Results 1 and 6: the preset's motion on both sections, its DTE and spectrum."""
    import jax.numpy as jnp
    import matplotlib.pyplot as plt
    import numpy as np

    import gearjax as gj
    from gearjax import plot

    t = time.perf_counter()
    model, r = case.model, case.model.r
    mo = gj.classify(model, case.y0, n_transient=case.n_trans, n_keep=case.n_keep)
    micro = np.asarray(mo.points)
    y_first = jnp.asarray(micro[0]) if np.all(np.isfinite(micro[0])) else case.y0
    # one trajectory for the spectrum (whole combination cycles: the sidebands fall on
    # bins) and the time trace (its first 40 meshes)
    n_spec = r * max(1, -(-42 // r)) if r > 1 else 64
    traj_spec = gj.simulate(model, y_first, n_spec, samples_per_mesh=32, start=mo.first)
    first40 = np.asarray(traj_spec.mesh) < mo.first + 40
    traj = type(traj_spec)._make([*(np.asarray(a)[first40] for a in traj_spec[:-1]),
                                  traj_spec.status])
    spec = gj.spectrum(traj_spec, model) if int(traj_spec.status) == gj.Status.OK else None
    fig = plot.identification(mo, traj_spec if spec is not None else None, spec, model)
    fig.savefig(out / "identification.png", dpi=130)
    plt.close(fig)
    report.add("sections", t, ["identification.png"], _motion_sentence(case, mo))
    return mo, traj


def _cluster_sizes(mo):
    """The points in each (non-empty) cluster of the motion on Σ_μ."""
    import numpy as np

    return [int(c) for c in np.atleast_1d(mo.cluster_sizes) if c > 0]


def _motion_sentence(case, mo):
    """Result 1 in one sentence of summary.txt."""
    import numpy as np

    contact = np.asarray(mo.contact)
    sizes = _cluster_sizes(mo)
    head = f"Motion of preset '{case.preset}' (Ω = {float(case.model.Omega):.3g}): {mo.label} — "
    if int(mo.micro_period) > 0:
        return (head + f"it repeats after p = {int(mo.micro_period)} meshes, i.e. "
                f"{int(mo.macro_period)} combination cycle(s) of r = {case.model.r}; on the "
                f"per-mesh section Σ_μ its points form {int(mo.n_clusters)} cluster(s) of "
                f"{', '.join(map(str, sizes[:6]))}{', …' if len(sizes) > 6 else ''} points, on "
                f"the per-cycle section Σ_M {int(mo.macro_period)} point(s); contact is lost "
                f"{contact[1]:.0%} of the time"
                + (f", back-side {contact[2]:.0%}" if contact[2] > 0 else "") + ".")
    return (head + f"no period within {case.n_keep} meshes; contact is lost {contact[1]:.0%} of "
            "the time.")


def _sweep(report, out, show, values):
    """Result 2, a jump and hysteresis: the showcase's run-up and run-down over ``values``."""
    import gearjax as gj

    t = time.perf_counter()
    sw = gj.sweep(show, "Omega", values, "both", n_keep=4 * show.r)  # two N-2 periods
    gj.save(sw, out / "sweep.nc")
    _figure(out / "bifurcation.png", (8, 4.2), lambda ax: _draw_sweep(sw, ax))
    report.add("sweep", t, ["bifurcation.png", "sweep.nc"], _sweep_sentence(sw))
    return sw


def _basin_map(report, out, show, n):
    """Result 3, coexisting attractors: the showcase's basins at Ω = `BASIN_OMEGA`, n × n."""
    import gearjax as gj
    from gearjax import plot

    t = time.perf_counter()
    bds = gj.basins(show.replace(Omega=BASIN_OMEGA), x=(-2.0, 4.0, n), v=(-2.0, 2.0, n))
    bds.attrs["Omega"] = BASIN_OMEGA
    gj.save(bds, out / "basins.nc")
    _figure(out / "basins.png", (6.8, 5), lambda ax: plot.basins(
        bds, ax=ax, title=f"'{SHOWCASE}' at Ω = {BASIN_OMEGA}: which motion each start state "
        f"reaches ({n} × {n} states at mesh 0, Σ_M)"))
    report.add("basins", t, ["basins.png", "basins.nc"], _basin_sentence(bds))
    return bds


def _dendrogram(report, out, show, values, ics, sw):
    """Result 4, the dendrogram: the showcase's attractors tracked over the sweep's values."""
    import gearjax as gj

    t = time.perf_counter()
    tr = gj.track_attractors(show, "Omega", values, ics=ics)
    gj.save(tr, out / "tracking.nc")
    _figure(out / "dendrogram.png", (7.5, 4.6), lambda ax: _draw_dendrogram(
        tr, sw, ax, f"'{SHOWCASE}': attractors against Ω, {ics} states per value; arrows: the "
        "sweep's jumps"))
    report.add("dendrogram", t, ["dendrogram.png", "tracking.nc"], _dendrogram_sentence(tr))
    return tr


def _identification(report, out, fit_job):
    """Result 5, identification: the example's fit (``fit_job``'s, or computed here)."""
    import matplotlib.pyplot as plt

    from gearjax import plot

    t = time.perf_counter()
    truth, res, fit_s = fit_job.result() if fit_job is not None else _identify()
    fig = plot.fit(res, truth=truth)
    fig.suptitle("identification: one combination cycle (399 meshes) of DTE with 0.2 μm noise; "
                 "pinion tooth 7 damaged (8 μm)", fontsize=9)
    fig.savefig(out / "fit.png", dpi=120)
    plt.close(fig)
    report.add("identification", t, ["fit.png"], _fit_sentence(res, truth))
    if fit_job is not None:
        report.times["identification (in its thread)"] = round(fit_s, 1)
    return truth, res


def _fitted_tooth(res):
    """(worst pinion tooth, δ_p, their standard errors, κ1, its standard error) of a fit."""
    import numpy as np

    dp, se = res.value("delta_p"), res.se("delta_p")
    worst = int(np.argmax(np.abs(dp)))
    return worst, dp, se, res.value("stiffness_harmonics")[0], res.se("stiffness_harmonics")[0]


def _fit_sentence(res, truth):
    """Result 5 in one sentence of summary.txt."""
    worst, dp, se, k1, k1se = _fitted_tooth(res)
    true_w = 1e6 * (truth.delta_p[worst] - truth.delta_g.mean())
    return (f"Identification: from one combination cycle ({truth.r} meshes) of DTE with 0.2 μm "
            f"noise, the fit (converged: {res.converged}) points at pinion tooth {worst} with "
            f"{dp[worst] * 1e6:.2f} ± {se[worst] * 1e6:.2f} μm (true {true_w:.2f} μm) and finds "
            f"κ1 = {k1:.4f} ± {k1se:.4f} (true 0.25), starting from no deviations and κ1 = 0.125.")


def _status(mo):
    """The trajectory status of the motion, by name."""
    import gearjax as gj

    return gj.status_names(int(mo.status))


def _summary(case, mo, sw, bds, tr, res, report, wall):
    """summary.json's content: the case, the motion and each result computed (JSON types)."""
    import numpy as np

    model = case.model
    contact = np.asarray(mo.contact)
    micro = np.asarray(mo.points)
    summary = {
        "preset": case.preset, "showcase": SHOWCASE, "r": model.r, "Omega": float(model.Omega),
        "omega_m_rad_s": case.pair.omega_m, "transient_meshes": case.n_trans,
        "kept_meshes": case.n_keep,
        "contact_fraction": {"forward": contact[0], "lost": contact[1], "back": contact[2]},
        "contact_loss_fraction": contact[1], "back_side_fraction": contact[2],
        "impacts_per_mesh": float(mo.impacts), "status": _status(mo),
        "motion": {"label": str(mo.label), "micro_period": int(mo.micro_period),
                   "macro_period": int(mo.macro_period), "n_clusters": int(mo.n_clusters),
                   "cluster_sizes": _cluster_sizes(mo),
                   "cluster_spread_b": float(mo.cluster_spread),
                   "residual": float(mo.residual)},
        "dte_range_um": [float(model.to_si(x=np.nanmin(micro[:, 0])).x),
                         float(model.to_si(x=np.nanmax(micro[:, 0])).x)],
        "sentences": report.sentences, "seconds": report.times, "wall_s": round(wall, 1),
    }
    if sw is not None:
        summary["sweep"] = {"jumps_up": _jumps(sw, "up"), "jumps_down": _jumps(sw, "down"),
                            "hysteresis": _intervals(sw.attrs["hysteresis"])}
    if bds is not None:
        summary["basins"] = {f"{bds['label'].values[a]}#{a}": float(bds["fraction"][a])
                             for a in range(bds.sizes["attractor"])}
    if tr is not None:
        summary["dendrogram_events"] = json.loads(tr.attrs["events"])
    if res is not None:
        worst, dp, se, k1, k1se = _fitted_tooth(res)
        summary["fit_damaged_tooth"] = {"worst_pinion_tooth": worst,
                                        "converged": bool(res.converged),
                                        "delta_p_um": float(dp[worst] * 1e6),
                                        "se_um": float(se[worst] * 1e6),
                                        "kappa1": float(k1), "kappa1_se": float(k1se)}
    return json.loads(json.dumps(summary, default=float))


def _summary_text(case, mo, report, wall):
    """summary.txt: the case's numbers, a sentence per result and the seconds per stage."""
    import numpy as np

    from gearjax import plot

    contact = np.asarray(mo.contact)
    head = [
        f"gearjax demo — preset '{case.preset}' (showcase of the sweep, basins and dendrogram: "
        f"'{SHOWCASE}')",
        f"  combination period r       : {case.model.r} meshes",
        f"  mesh frequency             : omega_m = {case.pair.omega_m:.6g} rad/s, Omega = "
        f"{float(case.model.Omega):.6g}",
        f"  meshes simulated           : {case.n_trans} transient + {case.n_keep} kept",
        f"  contact fwd / lost / back  : {contact[0]:.4f} / {contact[1]:.4f} / {contact[2]:.4f}",
        f"  impacts per mesh           : {float(mo.impacts):.4f}",
        f"  trajectory status          : {_status(mo)}",
        f"  identified motion          : {plot.verdict(mo)}",
        "",
        "What the figures show:",
    ]
    body = [f"- {s}" for s in report.sentences]
    tail = ["", f"wall time: {wall:.1f} s ("
            + ", ".join(f"{k} {v:g} s" for k, v in report.times.items()) + ")"]
    return "\n".join(head + body + tail) + "\n"


def _figure(path, size, draw, dpi=130):
    """One-panel figure: ``draw(ax)``, saved to ``path``."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=size, constrained_layout=True)
    draw(ax)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _draw_dendrogram(tr, sw, ax, title):
    from gearjax import plot

    plot.dendrogram(tr, sweep=sw, ax=ax, title=title)
    ax.set_yscale("log")  # smooth (≈ 0.2 b) and violent (tens of b) motions on one axis


def _draw_sweep(sw, ax, small=False):
    from gearjax import plot

    plot.bifurcation(sw, ax=ax, title=None if small else
                     "run-up (blue) and run-down (red) of '%s': Σ_μ points after each value's "
                     "transient" % SHOWCASE)
    for k, (a, b) in enumerate(_intervals(sw.attrs["hysteresis"])):
        if b > a:
            ax.axvspan(a, b, color="0.85", zorder=0, label="hysteresis" if k == 0 else None)
    for d, c in (("up", "tab:blue"), ("down", "tab:red")):
        for k, (w, _, _) in enumerate(_jumps(sw, d)):
            ax.axvline(w, color=c, lw=0.8, ls=":", label=f"run-{d} jump" if k == 0 else None)
    ax.legend(loc="upper left", fontsize=7, markerscale=2)


def _overview(path, preset, pair, model, mo, traj, sw, bds, tr, res, truth):
    """demo.png: the six results on one page (the README's figure)."""
    import matplotlib.pyplot as plt

    from gearjax import plot

    fig, axs = plt.subplots(2, 3, figsize=(16, 9.2), constrained_layout=True)
    (a, b, c), (d, e, f) = axs
    plot.motion(mo, model, ax=a, title=False)
    a.set_title(f"(a) '{preset}' on both sections: {mo.label}\n" + plot.verdict(mo).split(";")[0]
                .split(": ", 1)[-1], fontsize=9)
    if sw is not None:
        _draw_sweep(sw, b, small=True)
        b.set_title("(b) run-up / run-down over Ω: jumps (dotted) and hysteresis (grey)",
                    fontsize=9)
    else:
        b.set_axis_off()
    if bds is not None:
        plot.basins(bds, ax=c, title=f"(c) basins at Ω = {BASIN_OMEGA}: coexisting attractors")
    else:
        c.set_axis_off()
    if tr is not None:
        _draw_dendrogram(tr, sw, d, "(d) dendrogram: births, deaths, coexistence; arrows: the "
                         "sweep's jumps")
    else:
        d.set_axis_off()
    if res is not None:
        plot.deviations(res, "delta_p", truth=truth, ax=e)
        e.set_title(f"(e) identification from a noisy DTE record: the damaged tooth\n"
                    f"κ1 = {res.value('stiffness_harmonics')[0]:.4f} (true 0.25)", fontsize=9)
    else:
        e.set_axis_off()
    plot.time_trace(traj, model, si=True, ax=f)
    f.set_title(f"(f) '{preset}': DTE over 40 meshes, ω_m = {pair.omega_m:.4g} rad/s", fontsize=9)
    fig.suptitle("gearjax demo", fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
