"""Command line: ``gearjax demo`` (and later batch jobs)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def _demo(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import jax.numpy as jnp
    import numpy as np

    import gearjax as gj
    from gearjax import plot

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    pair = gj.presets.get(args.preset)
    model = pair.nondim()
    r = model.r
    y0 = jnp.array([float(model.Fm) + 1.0, 0.0])
    n_trans = args.transient_cycles * r
    n_keep = args.cycles * r
    print(f"gearjax demo: preset {args.preset!r}, r = {r}, Omega = {float(model.Omega):.4g}; "
          f"{n_trans} transient + {n_keep} kept meshes", flush=True)
    tr = gj.iterate(model, y0, n_trans, last_only=True)
    kept = gj.iterate(model, tr.y, n_keep, start=n_trans)
    micro = np.asarray(kept.y)
    macro = micro[r - 1::r]  # y_{n r}: after whole combination cycles
    traj = gj.simulate(model, tr.y, 40, samples_per_mesh=64, start=n_trans)
    contact = np.asarray(kept.contact).mean(axis=0)
    impacts = float(np.asarray(kept.impacts).mean())
    status = gj._engine.STATUS_NAMES[int(kept.status)]

    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(11, 3.6), constrained_layout=True,
                            gridspec_kw={"width_ratios": [1.6, 1]})
    plot.time_trace(traj, model, si=True, ax=axs[0])
    axs[0].set_title(f"DTE, 40 meshes after {n_trans} transient meshes", fontsize=9)
    plot.sections(micro, macro, model, ax=axs[1],
                  title=f"sections: {len(micro)} micro points, {len(macro)} macro points (r = {r})")
    fig.suptitle(f"gearjax demo — preset '{args.preset}', ω_m = {pair.omega_m:.4g} rad/s "
                 f"(Ω = {float(model.Omega):.3g})", fontsize=10)
    fig.savefig(out / "demo.png", dpi=130)
    plt.close(fig)

    summary = {
        "preset": args.preset,
        "r": r,
        "Omega": float(model.Omega),
        "omega_m_rad_s": pair.omega_m,
        "transient_meshes": n_trans,
        "kept_meshes": n_keep,
        "contact_fraction": {"forward": contact[0], "lost": contact[1], "back": contact[2]},
        "contact_loss_fraction": contact[1],
        "back_side_fraction": contact[2],
        "impacts_per_mesh": impacts,
        "status": status,
        "dte_range_um": [float(model.to_si(x=np.min(micro[:, 0])).x),
                         float(model.to_si(x=np.max(micro[:, 0])).x)],
    }
    summary = json.loads(json.dumps(summary, default=float))
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    lines = [
        f"gearjax demo — preset '{args.preset}'",
        f"combination period r        : {r} meshes",
        f"mesh frequency              : omega_m = {pair.omega_m:.6g} rad/s, Omega = {float(model.Omega):.6g}",
        f"meshes simulated            : {n_trans} transient + {n_keep} kept",
        f"time in forward contact     : {contact[0]:.4f}",
        f"contact-loss fraction       : {contact[1]:.4f} (lost contact)",
        f"back-side contact fraction  : {contact[2]:.4f}",
        f"impacts per mesh            : {impacts:.4f}",
        f"trajectory status           : {status}",
        f"wall time                   : {time.perf_counter() - t0:.1f} s",
    ]
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out / 'demo.png'}, {out / 'summary.txt'}, {out / 'summary.json'}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="gearjax", description="Spur gear pair nonlinear dynamics")
    sub = parser.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="simulate the default case and write a small report")
    d.add_argument("--out", default="gearjax-demo", help="output folder (default: gearjax-demo)")
    d.add_argument("--preset", default="seed", help="preset name (default: seed)")
    d.add_argument("--cycles", type=int, default=8, help="combination cycles kept (default 8)")
    d.add_argument("--transient-cycles", type=int, default=2,
                   help="combination cycles discarded as transient (default 2)")
    args = parser.parse_args(argv)
    try:
        if args.command == "demo":
            return _demo(args)
    except ValueError as exc:
        print(f"gearjax: error: {exc}", file=sys.stderr)
        return 2
    return 1


if __name__ == "__main__":
    sys.exit(main())
