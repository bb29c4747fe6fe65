"""Command line: ``gearjax demo``, ``bifurcation``, ``basins``, ``fit``, ``diagnose``, ``continue``,
``dendrogram``, ``map``, ``runup``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _demo(args) -> int:
    from . import demo as _demo

    return _demo.run(args)


def _read_config(path):
    """The options in a JSON (``.json``) or TOML (``.toml``) file, as a dict."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"--config {str(path)!r}: no such file")
    kind = "TOML" if p.suffix.lower() == ".toml" else "JSON"
    if p.suffix.lower() not in (".json", ".toml"):
        raise ValueError(f"--config {str(path)!r}: the file must end in .json or .toml, got "
                         f"{p.suffix or 'no suffix'!r}")
    try:
        if kind == "TOML":
            import tomllib

            cfg = tomllib.loads(p.read_text())
        else:
            cfg = json.loads(p.read_text())
    except (json.JSONDecodeError, ValueError) as exc:  # tomllib.TOMLDecodeError is a ValueError
        raise ValueError(f"--config {str(path)!r}: not valid {kind} ({exc})") from None
    if not isinstance(cfg, dict):
        raise ValueError(f"--config {str(path)!r}: must hold a {kind} table of options, got "
                         f"{type(cfg).__name__}")
    return cfg


def _check_option(name, value, action, path):
    """A config value against its command-line option: type, number of items, choices."""
    where = f"{name} = {value!r} in {path}"
    if action is None:
        return value
    if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
        if not isinstance(value, bool):
            raise ValueError(f"{where}: must be true or false")
        return value
    if isinstance(action, argparse._AppendAction):  # e.g. basins' --param NAME VALUE, repeated
        if not (isinstance(value, list) and all(isinstance(v, list) and len(v) == action.nargs
                                                for v in value)):
            raise ValueError(f"{where}: must be a list of [{', '.join(action.metavar or ())}] "
                             f"pairs" if action.metavar else f"{where}: must be a list of lists")
        return value
    items = value if action.nargs not in (None, "?") else [value]
    if action.nargs not in (None, "?"):
        if not isinstance(value, list):
            raise ValueError(f"{where}: must be a list of {action.nargs} values")
        if isinstance(action.nargs, int) and len(value) != action.nargs:
            raise ValueError(f"{where}: must hold {action.nargs} values, got {len(value)}")
    for v in items:
        if action.type in (int, float):
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and (
                action.type is float or float(v).is_integer())
            if not ok:
                raise ValueError(f"{where}: must be "
                                 f"{'an integer' if action.type is int else 'a number'}")
        elif action.type is None and action.choices is None and action.nargs in (None, "?") \
                and not isinstance(v, str):
            raise ValueError(f"{where}: must be a string")
        if action.choices is not None and v not in action.choices:
            raise ValueError(f"{where}: allowed: {sorted(action.choices)}")
    if action.type in (int, float) and action.nargs in (None, "?"):
        return action.type(value)
    return value


def _apply_config(args, allowed):
    """Options from ``args.config`` (a JSON or TOML file, keys spelt with _), checked
    against ``allowed`` and against the type and choices of the command-line option of the
    same name. Options given on the command line win over the file."""
    if not args.config:
        return
    cfg = _read_config(args.config)
    unknown = set(cfg) - set(allowed)
    if unknown:
        raise ValueError(f"unknown key(s) {sorted(unknown)} in {args.config}; allowed: "
                         f"{sorted(allowed)}")
    actions = getattr(args, "_actions", {})
    given: set[str] = getattr(args, "_given", set())
    for k, v in cfg.items():
        v = _check_option(k, v, actions.get(k), args.config)
        if k not in given:
            setattr(args, k, v)


def _given_options(argv):
    """The dests of the options given on the command line ``argv``: argparse itself parses
    it again with every default suppressed (so abbreviations and ``--opt=value`` count)."""
    parser, sub = _parser()
    for sp in sub.choices.values():
        for act in sp._actions:
            act.default = argparse.SUPPRESS
    return set(vars(parser.parse_args(argv))) - {"command"}


def _bifurcation_figure(ds, path, title):
    import matplotlib.pyplot as plt

    from gearjax import plot

    fig, ax = plt.subplots(figsize=(8, 4.2), constrained_layout=True)
    plot.bifurcation(ds, ax=ax, title=title)
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _bifurcation_cmd(args) -> int:
    """``gearjax bifurcation``: the diagram in saved chunks (resumable), its data and figure."""
    import matplotlib

    matplotlib.use("Agg")
    import numpy as np
    import xarray as xr

    import gearjax as gj

    from .._analyses.common import Progress

    _apply_config(args, {"preset", "format", "param", "start", "stop", "num", "ics", "n_transient",
                         "n_keep", "scale", "lyapunov", "chunk", "out", "scheduler"})
    system, values = _bifurcation_system(args)
    out = Path(args.out)
    chunks_dir = out / "chunks"
    chunks_dir.mkdir(parents=True, exist_ok=True)
    chunk = max(1, int(args.chunk))
    pieces = [values[i:i + chunk] for i in range(0, len(values), chunk)]
    bar = Progress(len(values), f"gearjax bifurcation {args.param}", True)
    ics = int(args.ics)
    kw = dict(ics=ics, n_transient=int(args.n_transient), n_keep=int(args.n_keep), scale=args.scale,
              lyapunov=True if args.lyapunov else "aperiodic")
    store = _claim_chunks(chunks_dir, args, values, chunk, kw)
    done, todo = _finished_chunks(store, pieces, bar)
    interrupted = _compute_chunks(args, system, pieces, todo, kw, store, done, bar)
    if not done:
        return 130
    ds = xr.concat([done[j] for j in sorted(done)], dim=args.param, combine_attrs="override")
    ds.attrs["complete"] = int(not interrupted and len(done) == len(pieces))
    data = gj.save(ds, out / f"bifurcation.{args.format}")
    _bifurcation_figure(ds, out / "bifurcation.png", f"preset '{args.preset}': {args.param} from "
                        f"{args.start} to {args.stop}, {ics} initial conditions, {args.scale} "
                        "section")
    labels, counts = np.unique(ds["label"].values, return_counts=True)
    print("labels:", dict(zip(labels.tolist(), counts.tolist())))
    print(f"wrote {data} and {out / 'bifurcation.png'}")
    return 130 if interrupted else 0


def _bifurcation_system(args):
    """The checked ``--param`` range: (the system it is set on, its values)."""
    import numpy as np

    import gearjax as gj

    for name in ("param", "start", "stop"):
        if getattr(args, name) is None:
            raise ValueError(f"--{name} is required (or give it in --config)")
    if int(args.num) < 1:
        raise ValueError(f"--num must be >= 1, got {args.num}")
    pair = gj.presets.get(args.preset)
    model = pair.nondim()
    # SI-only names go to the GearPair; the others (Omega, Fm, zeta, kappa1, e1, …, pitch_scale)
    # are the nondimensional ones of the Model
    system = pair if args.param in ("omega_m", "backlash", "k0", "m_eq") else model
    gj.with_parameter(system, args.param, float(args.start))  # validates the name early
    return system, np.linspace(float(args.start), float(args.stop), int(args.num))


def _claim_chunks(chunks_dir, args, values, chunk, kw):
    """The chunk store of ``chunks_dir`` for this run's settings (refused if it holds another
    run's chunks)."""
    import gearjax as gj

    # the chunks of an earlier run are reused only for the same settings
    settings = json.dumps({"preset": args.preset, "param": args.param, "values": values.tolist(),
                           "chunk": chunk, "gearjax": gj.__version__, **kw}, sort_keys=True)
    from .._analyses.common import ChunkStore

    return ChunkStore(chunks_dir, settings, instead="another --out")


def _finished_chunks(store, pieces, bar):
    """({index: chunk} of those an earlier run finished, the indices still to compute)."""
    import gearjax as gj

    done, todo = {}, []
    for j, vals in enumerate(pieces):
        ds = store.read(j, gj.load)
        if ds is not None:  # finished in an earlier run: keep it
            done[j] = ds
            bar.step(len(vals))
        else:
            todo.append(j)
    return done, todo


def _compute_chunks(args, system, pieces, todo, kw, store, done, bar) -> bool:
    """The chunks ``todo`` saved and put in ``done``; True where Ctrl-C interrupted them."""
    import gearjax as gj

    interrupted = False
    client = None
    if getattr(args, "scheduler", None):
        from .._core.distributed import as_completed_chunks, client_from

        client = client_from(args.scheduler)
        print(f"running {len(todo)} chunk(s) on the Dask cluster at {client.scheduler.address} "
              f"({len(client.scheduler_info()['workers'])} workers)", file=sys.stderr)
        results = as_completed_chunks(client, _bifurcation_piece,
                                      [(system, args.param, pieces[j]) for j in todo], (kw,),
                                      keys=todo)
    else:
        results = ((j, _bifurcation_piece(system, args.param, pieces[j], kw)) for j in todo)
    try:
        for j, ds in results:  # each chunk is written as it finishes
            if not ds.attrs.get("complete", 1):
                # Ctrl-C inside the chunk's own call (gj.bifurcation then returns what it
                # finished, complete = 0): an interruption of the run, not a chunk to keep
                raise KeyboardInterrupt
            store.write(j, lambda tmp, ds=ds: gj.save(ds, tmp))
            done[j] = ds
            bar.step(len(pieces[j]))
    except KeyboardInterrupt:
        interrupted = True
        print(f"\ninterrupted: keeping {len(done)} finished chunk(s) of {len(pieces)}",
              file=sys.stderr)
    finally:
        if client is not None:
            client.close()
    return interrupted


def _bifurcation_piece(system, param, values, kw):
    """One chunk of `gearjax bifurcation` (here or on a Dask worker)."""
    import gearjax as gj

    return gj.bifurcation(system, param, values, **kw)


def _basins_cmd(args) -> int:
    import matplotlib

    matplotlib.use("Agg")

    import gearjax as gj

    _apply_config(args, {"preset", "format", "param", "x", "v", "method", "section", "start",
                         "chunk", "out", "max_meshes", "batch", "scheduler", "step_tol"})
    step_tol = _step_tol(args.step_tol)
    pair = gj.presets.get(args.preset)
    system = pair.nondim()
    for item in args.param or []:
        if not isinstance(item, (list, tuple)) or len(item) != 2:
            raise ValueError(f"--param takes a name and a value, got {item!r}")
        name, value = item
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"--param {name}: the value must be a number, got {value!r}") from None
        if name in ("omega_m", "backlash", "k0", "m_eq"):  # SI names set on the GearPair
            gj.with_parameter(pair, name, value)
            pair = pair.replace(**{name: value})
            system = pair.nondim()
        else:
            system = gj.with_parameter(system, name, value)
    for name in ("x", "v"):
        val = getattr(args, name)
        if val is None or len(val) != 3:
            raise ValueError(f"--{name} takes lo hi n, got {val!r}")
    x = (float(args.x[0]), float(args.x[1]), int(float(args.x[2])))
    v = (float(args.v[0]), float(args.v[1]), int(float(args.v[2])))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    directory = out / "chunks" if args.method == "brute" else None
    kw: dict[str, Any] = {}
    if args.max_meshes is not None:
        kw["max_meshes"] = int(args.max_meshes)
    settings = gj.RunnerSettings(start=int(args.start),
                                 batch=None if args.batch is None else int(args.batch))
    client = None
    if getattr(args, "scheduler", None):
        from .._core.distributed import client_from

        client = client_from(args.scheduler)
        kw["client"] = client
    try:
        ds = gj.basins(system, x=x, v=v, method=args.method, section=args.section,
                       settings=settings, directory=directory, chunk=int(args.chunk),
                       progress=True, step_tol=step_tol, **kw)
    finally:
        if client is not None:
            client.close()
    data = gj.save(ds, out / f"basins.{args.format}")
    import matplotlib.pyplot as plt

    from gearjax import plot

    fig, ax = plt.subplots(figsize=(6.8, 5), constrained_layout=True)
    plot.basins(ds, ax=ax, title=f"preset '{args.preset}'"
                + "".join(f", {n} = {val}" for n, val in (args.param or []))
                + f": {args.method}, {args.section} section, r = {ds.attrs['r']}")
    fig.savefig(out / "basins.png", dpi=130)
    plt.close(fig)
    for a in range(ds.sizes["attractor"]):
        print(f"attractor {a}: {ds['label'].values[a]:8s} fraction {float(ds['fraction'][a]):.4f} "
              f"± {float(ds['fraction_error'][a]):.4f}")
    print(f"diverged {ds.attrs['diverged_fraction']:.4f}, unresolved "
          f"{ds.attrs['unresolved_fraction']:.4f}; basin entropy {ds.attrs['basin_entropy']:.3f}, "
          f"boundary {ds.attrs['boundary_basin_entropy']:.3f}")
    print(f"wrote {data} and {out / 'basins.png'}")
    return 0 if ds.attrs["complete"] else 130


def _first_mesh(value):
    """``--first-mesh``: a mesh index >= 0, or None for 'none'."""
    if str(value).lower() == "none":
        return None
    if str(value).isdigit():
        return int(value)
    raise ValueError(f"--first-mesh must be a mesh index >= 0 or 'none', got {value!r}")


def _fit_cmd(args) -> int:
    import matplotlib

    matplotlib.use("Agg")

    import gearjax as gj

    tpl_path = Path(args.template)
    template = gj.GearPair.from_json(tpl_path) if tpl_path.exists() else None
    if template is None:
        raise ValueError(f"--template {args.template!r}: no such file (a GearPair JSON, "
                         "see GearPair.to_json)")
    first = _first_mesh(args.first_mesh)
    omega_m = float(args.omega_m) if args.omega_m is not None else template.omega_m
    record = gj.load_record(args.record, omega_m=omega_m, quantity=args.quantity, unit=args.unit,
                            first_mesh=first)
    kw = dict(free=args.free, segment_meshes=int(args.segment_meshes), gradient=args.gradient,
              max_iterations=int(args.max_iterations), gauge=args.gauge, initial=args.initial)
    res = gj.fit(record, template, progress=True, **kw)
    out = Path(args.out)
    res.save(out)
    import matplotlib.pyplot as plt

    from gearjax import plot

    truth = gj.GearPair.from_json(args.truth) if args.truth else None
    fig = plot.fit(res, truth=truth)
    fig.savefig(out / "fit.png", dpi=130)
    plt.close(fig)
    print(res.summary().split("\n  ")[0])
    print("wrote " + ", ".join(str(out / n) for n in ("pair.json", "parameters.csv", "residual.npz",
                                                     "fit.json", "summary.txt", "fit.png")))
    return 0 if res.converged else 3


def _is_encoder_file(path: Path) -> bool:
    """Whether a record file holds encoder angles (theta_p, theta_g) rather than a TE/DTE."""
    import numpy as np

    if path.suffix == ".npz" and path.exists():
        with np.load(path, allow_pickle=False) as z:
            return "theta_p" in z.files
    if path.suffix in (".csv", ".txt") and path.exists():
        for ln in path.read_text().splitlines():
            if ln.strip() and not ln.startswith("#"):
                return "theta_p" in ln.lower()
    return False


def _diagnose_cmd(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import gearjax as gj
    from gearjax import plot

    base = gj.Fit.load(args.baseline)
    path = Path(args.record)
    if not path.exists():
        raise ValueError(f"RECORD {args.record!r}: no such file")
    encoders = _is_encoder_file(path)
    # --first-mesh not given: 0 for a TE record, the tachos' for an encoder record
    first = (_first_mesh(args.first_mesh) if args.first_mesh is not None
             else (None if encoders else 0))
    if encoders:
        radii = args.base_radii
        if radii is None:
            if base.pair.geometry is None:
                raise ValueError("--base-radii R_BP R_BG is needed for an encoder record (the "
                                 "baseline pair has no geometry to take them from)")
            radii = gj.GearGeometry.from_json(base.pair.geometry).base_radius
        kw = {} if args.samples_per_mesh is None else {"samples_per_mesh": args.samples_per_mesh}
        record = gj.load_encoders(path, base_radii=radii, teeth=(base.pair.Zp, base.pair.Zg),
                                  first_mesh=first, **kw)
        for n in record.notes:
            print(f"record: {n}")
    else:
        omega_m = float(args.omega_m) if args.omega_m is not None else base.pair.omega_m
        record = gj.load_record(path, omega_m=omega_m, quantity=args.quantity, unit=args.unit,
                                first_mesh=first)
    diag = gj.diagnose(record, base, alpha=float(args.alpha), correction=args.correction,
                       fit_options={"progress": True, "segment_meshes": int(args.segment_meshes)})
    out = Path(args.out)
    diag.save(out)
    fig = plot.diagnosis(diag)
    fig.savefig(out / "diagnosis.png", dpi=130)
    plt.close(fig)
    print(diag.sentence)
    print("wrote " + ", ".join(str(out / n) for n in ("diagnosis.csv", "summary.txt",
                                                     "diagnosis.png", "baseline/", "current/")))
    return 0


def _continue_cmd(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    import gearjax as gj
    from gearjax import plot

    from .._systems.base import parameter_setter

    _apply_config(args, {"preset", "format", "param", "start", "stop", "period", "ds", "ds_max",
                         "max_points", "doublings", "out"})
    if args.stop is None:
        raise ValueError("--stop is required (or give it in --config)")
    pair = gj.presets.get(args.preset)
    model = pair.nondim()
    if args.start is not None:
        model = gj.with_parameter(model, args.param, float(args.start))
    base, _, p0 = parameter_setter(model, args.param)
    n = int(args.period)
    if n < 1:
        raise ValueError(f"--period must be >= 1 (combination cycles), got {n}")
    y0 = gj.presets.initial_state(pair)
    y_settled = gj.poincare(base, y0, 400 * base.r, 1).points[-1]  # after a transient
    orbit = gj.find_periodic_orbit(base, y_settled, n, start=0)
    if not bool(orbit.converged):
        raise ValueError(f"no period-{n} orbit found at {args.param} = {p0} from the preset's "
                         "initial state (try --period, --start)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    kw: dict[str, Any] = dict(ds=float(args.ds), ds_max=float(args.ds_max),
                              max_points=int(args.max_points), progress=True)
    kw["ds_min"] = min(1e-6, kw["ds"])
    br = gj.continue_orbit(base, orbit, args.param, float(args.stop), **kw)
    branches = [br]
    if args.doublings:
        for i, e in enumerate(json.loads(br.attrs["events"])):
            if e["type"] == "period-doubling":
                branches.append(gj.switch_branch(base, br, i, p0, **kw))
    for j, b in enumerate(branches):
        gj.save(b, out / f"branch_{j}.{args.format}")
    events = [{"branch": j, **e}
              for j, b in enumerate(branches) for e in json.loads(b.attrs["events"])]
    (out / "events.json").write_text(json.dumps(events, indent=1))
    fig, ax = plt.subplots(figsize=(7, 4.4), constrained_layout=True)
    plot.branches(*branches, ax=ax, variable="amplitude",
                  labels=[f"branch {j}: n = {b.attrs['n']}" for j, b in enumerate(branches)])
    ax.set_title(f"preset '{args.preset}': continuation in {args.param}", fontsize=9)
    fig.savefig(out / "branches.png", dpi=130)
    plt.close(fig)
    for j, b in enumerate(branches):
        print(f"branch {j}: n = {b.attrs['n']}, {b.sizes['point']} points, {args.param} from "
              f"{float(np.min(b['param'])):.6g} to {float(np.max(b['param'])):.6g}, stop: "
              f"{b.attrs['stop_reason']}")
    for e in events:
        print(f"  branch {e['branch']}: {e['type']} at {args.param} = {e['param']:.10g}")
    print(f"wrote {out}/branch_*.{args.format}, events.json, branches.png")
    return 0


def _dendrogram_cmd(args) -> int:
    """``gearjax dendrogram``: the tracking, sweep and branches, their figure and summary.txt."""
    import matplotlib

    matplotlib.use("Agg")
    import numpy as np

    import gearjax as gj

    _apply_config(args, {"preset", "format", "param", "start", "stop", "num", "ics", "seeds",
                         "sweep", "branches", "out", "scheduler", "step_tol"})
    _step_tol(args.step_tol)
    for name in ("start", "stop"):
        if getattr(args, name) is None:
            raise ValueError(f"--{name} is required (or give it in --config)")
    if int(args.num) < 2:
        raise ValueError(f"--num must be >= 2 values, got {args.num}")
    pair = gj.presets.get(args.preset)
    system = pair if args.param in ("omega_m", "backlash", "k0", "m_eq") else pair.nondim()
    values = np.linspace(float(args.start), float(args.stop), int(args.num))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tr = _track(args, system, values)
    gj.save(tr, out / f"tracking.{args.format}")
    sw = None
    if args.sweep and tr.attrs["complete"]:
        sw = gj.sweep(system, args.param, values, progress=True)
        gj.save(sw, out / f"sweep.{args.format}")
    brs = []
    if args.branches and tr.attrs["complete"]:
        brs = _dendrogram_branches(args, pair, system, values, out)
    events = json.loads(tr.attrs["events"])
    (out / "events.json").write_text(json.dumps(events, indent=1))
    _dendrogram_figure(args, tr, brs, sw, values, out / "dendrogram.png")
    lines = _dendrogram_summary(args, tr, sw, values, events)
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    ext = args.format
    print(f"wrote {out}/tracking.{ext}, events.json, dendrogram.png, summary.txt"
          + (f", sweep.{ext}" if sw is not None else "") + (f", branch_*.{ext}" if brs else ""))
    return 0 if tr.attrs["complete"] else 130


def _track(args, system, values):
    """The attractors tracked over ``values``, on ``--scheduler``'s Dask cluster where given."""
    import gearjax as gj

    client = None
    if getattr(args, "scheduler", None):
        from .._core.distributed import client_from

        client = client_from(args.scheduler)
        print(f"running the values' first waves on the Dask cluster at "
              f"{client.scheduler.address}", file=sys.stderr)
    try:
        return gj.track_attractors(system, args.param, values, ics=int(args.ics),
                                   seeds=int(args.seeds), progress=True, client=client,
                                   step_tol=_step_tol(args.step_tol))
    finally:
        if client is not None:
            client.close()


def _dendrogram_branches(args, pair, system, values, out):
    """``--branches``: the P-1 branch from the first value and its doubled branches, saved."""
    import gearjax as gj

    brs = []
    model = pair.nondim()  # (system is the pair or this model)
    if args.param in ("omega_m", "backlash", "k0", "m_eq"):
        raise ValueError("--branches continues in nondimensional names (Omega, Fm, zeta, "
                         f"kappa1, …); got {args.param!r}")
    m0 = gj.with_parameter(model, args.param, float(values[0]))
    y0 = gj.poincare(m0, gj.presets.initial_state(pair), 400 * m0.r, 1).points[-1]
    orbit = gj.find_periodic_orbit(m0, y0, 1)
    if bool(orbit.converged):
        br = gj.continue_orbit(m0, orbit, args.param, float(values[-1]), ds=0.02, ds_max=0.05)
        brs.append(br)
        for i, e in enumerate(json.loads(br.attrs["events"])):
            if e["type"] == "period-doubling":
                brs.append(gj.switch_branch(m0, br, i, float(values[0]), ds=0.01, ds_max=0.04,
                                            max_points=300))
    for j, b in enumerate(brs):
        gj.save(b, out / f"branch_{j}.{args.format}")
    return brs


def _dendrogram_figure(args, tr, brs, sw, values, path):
    """dendrogram.png: the tracked attractors, the branches and the sweep's jumps."""
    import matplotlib.pyplot as plt
    import numpy as np

    from gearjax import plot

    fig, ax = plt.subplots(figsize=(7.5, 4.6), constrained_layout=True)
    plot.dendrogram(tr, branches=brs, sweep=sw, ax=ax,
                    title=f"preset '{args.preset}': attractors against {args.param}, "
                    f"{int(args.ics)} states per value")
    lo, hi = float(np.min(values)), float(np.max(values))
    ax.set_xlim(lo - 0.02 * (hi - lo), hi + 0.02 * (hi - lo))
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _dendrogram_summary(args, tr, sw, values, events):
    """The lines of summary.txt: the range, the attractors' events and the sweep's jumps."""
    import numpy as np

    lo, hi = float(np.min(values)), float(np.max(values))
    lines = [f"gearjax dendrogram — preset '{args.preset}', {args.param} from {lo:g} to {hi:g} "
             f"({len(tr[args.param])} of {len(values)} values), {int(args.ics)} states per value",
             f"attractors: {tr.sizes['attractor']}"]
    for e in events:
        if e["type"] == "change":
            lines.append(f"  attractor {e['attractor']}: {e['from']} -> {e['to']} between "
                         f"{e['previous']:.6g} and {e['param']:.6g}")
        else:
            other = e.get("previous", e.get("next"))
            lines.append(f"  attractor {e['attractor']} ({e['label']}): {e['type']} between "
                         f"{min(other, e['param']):.6g} and {max(other, e['param']):.6g}")
    if sw is not None:
        lines.append(f"sweep: jumps up {sw.attrs['jumps_up']}, down {sw.attrs['jumps_down']}, "
                     f"hysteresis {sw.attrs['hysteresis']}")
    return lines


_SI_ONLY = ("omega_m", "backlash", "k0", "m_eq")


def _map_system(args):
    """(the pair, the system the map runs on, its description): the preset or the drawing
    (``--geometry``), then the nondimensional model, or the pair itself where a parameter
    is an SI name (omega_m, backlash, k0, m_eq: then Fm is in N)."""
    import gearjax as gj

    if args.geometry:
        p = Path(args.geometry)
        if not p.is_file():
            raise ValueError(f"--geometry {str(p)!r}: no such file")
        g = gj.GearGeometry.from_json(p.read_text())
        for name in ("torque", "speed"):
            if getattr(args, name) is None:
                what = "N m on the pinion" if name == "torque" else "rad/s of the pinion"
                raise ValueError(f"--geometry needs --{name} ({what})")
        pair = gj.GearPair.from_geometry(g, torque=float(args.torque), speed=float(args.speed),
                                         damping_ratio=float(args.damping), grade=args.grade)
        what = f"the drawing {p.name}" + (f", ISO class {args.grade}" if args.grade else "")
    else:
        pair = gj.presets.get(args.preset)
        what = f"preset '{args.preset}'"
    si = any(a[0] in _SI_ONLY for a in (args.p1, args.p2))
    return pair, (pair if si else pair.nondim()), what


def _axis_arg(name, val):
    if val is None or len(val) != 4:
        raise ValueError(f"--{name} takes NAME LO HI N, got {val!r}")
    try:
        lo, hi, n = float(val[1]), float(val[2]), int(float(val[3]))
    except (TypeError, ValueError):
        raise ValueError(f"--{name} {' '.join(map(str, val))}: LO and HI must be numbers and N an "
                         "integer") from None
    if n < 1:
        raise ValueError(f"--{name}: N must be >= 1, got {n}")
    import numpy as np

    return str(val[0]), np.linspace(lo, hi, n)


def _map_cmd(args) -> int:
    import matplotlib

    matplotlib.use("Agg")

    import gearjax as gj

    _apply_config(args, {"preset", "geometry", "torque", "speed", "damping", "grade", "format",
                         "p1", "p2", "ics", "seeds", "min_basin_stability", "max_amplitude",
                         "max_impacts", "out", "scheduler", "step_tol"})
    step_tol = _step_tol(args.step_tol)
    (n1, v1), (n2, v2) = _axis_arg("p1", args.p1), _axis_arg("p2", args.p2)
    pair, system, what = _map_system(args)
    th = {"basin_stability": float(args.min_basin_stability)}
    if args.max_amplitude is not None:
        th["amplitude"] = float(args.max_amplitude)
    if args.max_impacts is not None:
        th["worst_impacts"] = float(args.max_impacts)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    client = None
    if getattr(args, "scheduler", None):
        from .._core.distributed import client_from

        client = client_from(args.scheduler)
        print(f"running the map's rows on the Dask cluster at {client.scheduler.address}",
              file=sys.stderr)
    try:
        ds = gj.operating_map(system, {n1: v1, n2: v2}, ics=int(args.ics), seeds=int(args.seeds),
                              thresholds=th, directory=out / "rows", progress=True, client=client,
                              step_tol=step_tol)
    finally:
        if client is not None:
            client.close()
    data = gj.save(ds, out / f"map.{args.format}")
    import matplotlib.pyplot as plt

    from gearjax import plot

    fig, ax = plt.subplots(figsize=(7.2, 5), constrained_layout=True)
    plot.operating_map(ds, ax=ax, title=f"{what}: basin stability of the smooth motion, "
                       f"{int(args.ics)} states per point; safe (white): {th}")
    fig.savefig(out / "map.png", dpi=130)
    plt.close(fig)
    lines = _map_summary(ds, what, n1, v1, n2, v2)
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {data}, {out}/map.png, summary.txt (finished rows kept in {out}/rows)")
    return 0 if ds.attrs["complete"] else 130


def _map_summary(ds, what, n1, v1, n2, v2):
    import numpy as np

    done = ds["computed"].values
    n = ds["n_attractors"].values
    lines = [f"gearjax map — {what}: {n1} from {v1[0]:g} to {v1[-1]:g} ({len(v1)}), {n2} from "
             f"{v2[0]:g} to {v2[-1]:g} ({len(v2)}), {ds.attrs['n_ics']} states per point",
             f"points computed: {int(done.sum())} of {done.size}",
             f"attractor identities: {ds.sizes['attractor']} "
             f"({', '.join(sorted(set(ds['label'].values.ravel()) - {''}))})",
             f"multi-stable points: {int(np.sum((n > 1) & done))}; chaos at "
             f"{int(np.sum(ds['chaos'].values & done))}; no smooth attractor at "
             f"{ds.attrs['no_desired']}",
             f"safe points: {int(ds['safe'].values.sum())} "
             f"(thresholds {ds.attrs['thresholds']})"]
    bs = np.where(done, ds["basin_stability"].values, np.nan)
    if np.any(done):
        lines.append(f"basin stability of the smooth motion: min {np.nanmin(bs):.3f}, mean "
                     f"{np.nanmean(bs):.3f}, max {np.nanmax(bs):.3f}")
    return lines


def _runup_cmd(args) -> int:
    import matplotlib

    matplotlib.use("Agg")

    import numpy as np

    import gearjax as gj

    _apply_config(args, {"preset", "format", "start", "stop", "rates", "sweep_step", "out"})
    if not args.rates:
        raise ValueError("--rates takes one or more positive rates dΩ/dτ, got none")
    model = gj.presets.get(args.preset).nondim()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs, lines = [], [f"gearjax runup — preset '{args.preset}', Omega {args.start:g} -> "
                       f"{args.stop:g}"]
    for i, rate in enumerate(args.rates):
        ds = gj.run_up(model, (float(args.start), float(args.stop)), float(rate))
        gj.save(ds, out / f"runup_{i}.{args.format}")
        runs.append(ds)
        lines.append(f"rate {float(rate):g} per tau^2: {ds.sizes['mesh']} meshes, jumps at Omega "
                     f"{json.loads(ds.attrs['jumps'])}")
    lo, hi = sorted((float(args.start), float(args.stop)))
    sw = gj.sweep(model, "Omega", np.arange(lo, hi + 1e-9, float(args.sweep_step)),
                  "up" if args.stop > args.start else "down", progress=True)
    gj.save(sw, out / f"sweep.{args.format}")
    d = "up" if args.stop > args.start else "down"
    lines.append(f"quasi-static sweep ({args.sweep_step:g} apart): jumps {sw.attrs[f'jumps_{d}']}")
    import matplotlib.pyplot as plt

    from gearjax import plot

    fig, ax = plt.subplots(figsize=(7.5, 4.2), constrained_layout=True)
    plot.run_up(runs, sweep=sw, ax=ax, title=f"preset '{args.preset}': run-ups at finite rates "
                "over the quasi-static sweep")
    fig.savefig(out / "runup.png", dpi=130)
    plt.close(fig)
    (out / "summary.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out}/runup_*.{args.format}, sweep.{args.format}, runup.png, summary.txt")
    return 0


def _add_format(parser, sub):
    # `gearjax CMD --help` opens with the command's line from `gearjax --help`
    parser.description = next(a.help for a in sub._choices_actions
                              if a.dest == parser.prog.split()[-1])
    parser.add_argument("--format", default="npz", choices=("npz", "nc"),
                        help="file format of the data: npz (numpy, default) or nc (NetCDF-4, "
                        "readable by xarray.open_dataset); either loads with gj.load")


def _add_step_tol(parser):
    parser.add_argument("--step-tol", dest="step_tol", type=str, default="1e-9",
                        help="for a smooth gj.ForcedSystem: the relative accuracy of the period "
                        "map that picks the automatic fixed step (default 1e-9), or 'none' for "
                        "its own adaptive solver (the analyses' step_tol; the result's attrs "
                        "record the choice). The gear presets run on the exact engine, which it "
                        "does not change")


def _step_tol(value):
    """``--step-tol`` (a string from the command line, a number or a string from a config
    file): a positive number, or None for 'none'."""
    import math

    if isinstance(value, str) and value.strip().lower() == "none":
        return None
    try:
        tol = float(value) if not isinstance(value, bool) else math.nan
    except (TypeError, ValueError):
        tol = math.nan
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"--step-tol must be a positive number (the relative accuracy of the "
                         f"period map) or 'none' (the system's own adaptive solver), got {value!r}")
    return tol


_CONFIG_HELP = ("a JSON or TOML file with any of the options below (keys with _; the command "
                "line wins)")


def _demo_parser(sub):
    """``gearjax demo``'s options."""
    d = sub.add_parser("demo", help="the phenomena in about 90 s: neighbouring periodic motion on "
                       "both sections, a jump and hysteresis, basins, a dendrogram, an "
                       "identification; figures and summary.txt")
    d.add_argument("--out", default="gearjax-demo", help="output folder (default: gearjax-demo)")
    d.add_argument("--preset", default="neighboring_p2",
                   help="case of the sections panel (default: neighboring_p2; 'seed' for the seed "
                   "table's case); the sweep, basins and dendrogram always use neighboring_p2")
    d.add_argument("--cycles", type=int, default=8, help="combination cycles kept (default 8)")
    d.add_argument("--transient-cycles", type=int, default=None,
                   help="combination cycles discarded as transient (default: 300 meshes' worth, "
                   "at least 2)")
    d.add_argument("--sweep-points", "--bifurcation-points", dest="sweep_points", type=int,
                   default=17, help="values of Ω in the run-up/run-down sweep and the dendrogram "
                   "(0: neither; default 17)")
    d.add_argument("--basin-points", dest="basin_points", type=int, default=50,
                   help="grid points per axis of the basin map (0: none; default 50)")
    d.add_argument("--dendrogram-ics", dest="dendrogram_ics", type=int, default=16,
                   help="random initial states per value of the dendrogram (0: none; default 16)")
    d.add_argument("--no-fit", dest="fit", action="store_false",
                   help="skip the identification example (fit.png)")
    d.add_argument("--sequential", action="store_true",
                   help="compute the identification after the rest instead of alongside it "
                   "(slower; the baseline of benchmarks/demo.py)")


def _bifurcation_parser(sub):
    """``gearjax bifurcation``'s options."""
    b = sub.add_parser("bifurcation", help="a bifurcation diagram: data (bifurcation.npz, or "
                       "bifurcation.nc with --format nc) and figure (bifurcation.png)")
    _add_format(b, sub)
    b.add_argument("--config", help=_CONFIG_HELP)
    b.add_argument("--preset", default="seed", help="preset name (default: seed)")
    b.add_argument("--param", help="parameter: nondimensional (Omega, Fm, zeta, kappa1, e1, …, "
                   "pitch_scale) or SI (omega_m [rad/s], backlash [m], k0, m_eq)")
    b.add_argument("--start", type=float)
    b.add_argument("--stop", type=float)
    b.add_argument("--num", type=int, default=50)
    b.add_argument("--ics", type=int, default=16, help="random initial conditions per value")
    b.add_argument("--n-transient", dest="n_transient", type=int, default=300)
    b.add_argument("--n-keep", dest="n_keep", type=int, default=64)
    b.add_argument("--scale", choices=("micro", "macro"), default="micro")
    b.add_argument("--lyapunov", action="store_true", help="λ_max for every point")
    b.add_argument("--chunk", type=int, default=20, help="values per saved chunk (default 20)")
    b.add_argument("--scheduler", help="run the chunks on a Dask cluster: the scheduler's address "
                   "(tcp://host:8786) or its scheduler file (.json); needs gearjax[distributed]")
    b.add_argument("--out", default="gearjax-bifurcation", help="output folder")


def _basins_parser(sub):
    """``gearjax basins``'s options."""
    c = sub.add_parser("basins", help="a basin map: data (basins.npz, or basins.nc with "
                       "--format nc) and figure (basins.png)")
    _add_format(c, sub)
    c.add_argument("--config", help=_CONFIG_HELP)
    c.add_argument("--preset", default="bistable", help="preset name (default: bistable)")
    c.add_argument("--param", nargs=2, action="append", metavar=("NAME", "VALUE"),
                   help="set a parameter (repeatable): nondimensional (Omega, Fm, zeta, kappa1, "
                   "e1, …, pitch_scale) or SI (omega_m [rad/s], backlash [m], k0, m_eq)")
    c.add_argument("--x", nargs=3, default=["-2", "4", "100"], metavar=("LO", "HI", "N"),
                   help="grid of x̄ = x/b (default -2 4 100)")
    c.add_argument("--v", nargs=3, default=["-2", "2", "100"], metavar=("LO", "HI", "N"),
                   help="grid of x̄' (default -2 2 100)")
    c.add_argument("--method", choices=("brute", "cell"), default="brute")
    c.add_argument("--section", choices=("macro", "micro"), default="macro")
    c.add_argument("--start", type=int, default=0, help="mesh index of the grid states")
    c.add_argument("--chunk", type=int, default=16384, help="grid points per saved chunk")
    c.add_argument("--scheduler", help="run the chunks after the first on a Dask cluster: the "
                   "scheduler's address (tcp://host:8786) or its scheduler file (.json)")
    c.add_argument("--max-meshes", dest="max_meshes", type=int, default=None)
    c.add_argument("--batch", type=int, default=None, help="trajectories advanced together")
    _add_step_tol(c)
    c.add_argument("--out", default="gearjax-basins", help="output folder")


def _fit_parser(sub):
    """``gearjax fit``'s options."""
    f = sub.add_parser("fit", help="fit a GearPair to a transmission-error record (CSV or NPZ)")
    f.add_argument("record", help="the record: CSV with a header naming t and dte or te, or NPZ")
    f.add_argument("--template", required=True, help="GearPair JSON with the fixed fields and "
                   "starting values (GearPair.to_json)")
    f.add_argument("--free", default="stiffness_harmonics,stiffness_phases,delta_p,delta_g",
                   help="comma-separated fields to fit (default: the stiffness harmonics and "
                   "phases and both gears' pitch deviations)")
    f.add_argument("--omega-m", dest="omega_m", default=None,
                   help="mesh frequency of the record [rad/s] (default: the template's)")
    f.add_argument("--quantity", choices=("dte", "te"), default=None)
    f.add_argument("--unit", choices=("m", "um"), default=None)
    f.add_argument("--first-mesh", dest="first_mesh", default="0",
                   help="mesh index at t = 0, or 'none' to search the phase (default 0)")
    f.add_argument("--segment-meshes", dest="segment_meshes", default=8, type=int)
    f.add_argument("--gradient", choices=("exact", "smooth"), default="exact")
    f.add_argument("--gauge", choices=("delta_g", "delta_p"), default="delta_g")
    f.add_argument("--initial", choices=("auto", "linear", "template"), default="auto")
    f.add_argument("--max-iterations", dest="max_iterations", default=200, type=int)
    f.add_argument("--truth", default=None, help="GearPair JSON of the true pair, for the figure")
    f.add_argument("--out", default="gearjax-fit", help="output folder")


def _diagnose_parser(sub):
    """``gearjax diagnose``'s options."""
    d = sub.add_parser("diagnose", help="what changed since a healthy baseline fit: per-tooth "
                       "changes with significance (diagnosis.csv, summary.txt, diagnosis.png)")
    d.add_argument("record", help="the current record: a TE/DTE record (CSV or NPZ, as for "
                   "'gearjax fit') or encoder angles (columns t, theta_p, theta_g, optional "
                   "tacho, tacho_g: gj.load_encoders)")
    d.add_argument("--baseline", required=True, help="folder of the healthy fit (Fit.save, "
                   "'gearjax fit --out')")
    d.add_argument("--alpha", default=0.01, type=float,
                   help="family-wise false-alarm rate (default 0.01)")
    d.add_argument("--correction", choices=("holm", "bonferroni"), default="holm")
    d.add_argument("--omega-m", dest="omega_m", default=None,
                   help="mesh frequency of a TE record [rad/s] (default: the baseline's)")
    d.add_argument("--quantity", choices=("dte", "te"), default=None)
    d.add_argument("--unit", choices=("m", "um"), default=None)
    d.add_argument("--first-mesh", dest="first_mesh", default=None,
                   help="mesh index at t = 0, or 'none' (default: 0 for a TE record, the "
                   "tachos' for an encoder record)")
    d.add_argument("--base-radii", dest="base_radii", nargs=2, type=float, default=None,
                   metavar=("R_BP", "R_BG"), help="base radii [m] for an encoder record "
                   "(default: the baseline pair's geometry)")
    d.add_argument("--samples-per-mesh", dest="samples_per_mesh", type=int, default=None,
                   help="resampling of an encoder record (default: its own density)")
    d.add_argument("--segment-meshes", dest="segment_meshes", default=8, type=int)
    d.add_argument("--out", default="gearjax-diagnosis", help="output folder")


def _continue_parser(sub):
    """``gearjax continue``'s options."""
    k = sub.add_parser("continue", help="continue a periodic orbit in a parameter: branches "
                       "(branch_J.npz, or .nc with --format nc), events.json and branches.png")
    _add_format(k, sub)
    k.add_argument("--config", help=_CONFIG_HELP)
    k.add_argument("--preset", default="perfect_p2", help="preset name (default: perfect_p2)")
    k.add_argument("--param", default="Omega", help="nondimensional parameter: Omega, zeta, Fm, "
                   "kappa1, e1, … (default Omega)")
    k.add_argument("--start", type=float, default=None,
                   help="starting value (default: the preset's)")
    k.add_argument("--stop", type=float, help="the value to continue to")
    k.add_argument("--period", type=int, default=1, help="period n of the orbit on Σ_M (default 1)")
    k.add_argument("--ds", type=float, default=0.02)
    k.add_argument("--ds-max", dest="ds_max", type=float, default=0.05)
    k.add_argument("--max-points", dest="max_points", type=int, default=500)
    k.add_argument("--doublings", action="store_true",
                   help="also continue the doubled branch from every period doubling, back to "
                        "--start")
    k.add_argument("--out", default="gearjax-continue", help="output folder")


def _dendrogram_parser(sub):
    """``gearjax dendrogram``'s options."""
    g = sub.add_parser("dendrogram", help="attractors tracked across a parameter: data "
                       "(tracking.npz, or .nc with --format nc), events, summary.txt and "
                       "dendrogram.png")
    _add_format(g, sub)
    g.add_argument("--config", help=_CONFIG_HELP)
    g.add_argument("--preset", default="perfect_p2", help="preset name (default: perfect_p2)")
    g.add_argument("--param", default="Omega", help="parameter, as for bifurcation (default Omega)")
    g.add_argument("--start", type=float)
    g.add_argument("--stop", type=float)
    g.add_argument("--num", type=int, default=50)
    g.add_argument("--ics", type=int, default=256, help="random initial states per value")
    g.add_argument("--seeds", type=int, default=4,
                   help="seeds per attractor from the previous value")
    _add_step_tol(g)
    g.add_argument("--no-sweep", dest="sweep", action="store_false",
                   help="skip the run-up/run-down sweep (its jumps are drawn as arrows)")
    g.add_argument("--branches", action="store_true",
                   help="also continue the P-1 branch and its doubled branches (dashed where "
                        "unstable)")
    g.add_argument("--out", default="gearjax-dendrogram", help="output folder")
    g.add_argument("--scheduler", help="track on a Dask cluster (every value's fixed states on "
                   "the workers): the scheduler's address (tcp://host:8786) or its scheduler "
                   "file (.json); needs gearjax[distributed]")


def _map_parser(sub):
    """``gearjax map``'s options."""
    g = sub.add_parser("map", help="safe operating zones over two parameters: data (map.npz, or "
                       ".nc with --format nc), map.png and summary.txt; resumable")
    _add_format(g, sub)
    g.add_argument("--config", help=_CONFIG_HELP)
    g.add_argument("--preset", default="neighboring_p2",
                   help="preset name (default: neighboring_p2)")
    g.add_argument("--geometry", help="a gear drawing instead of a preset: a gj.GearGeometry "
                   "JSON file (GearGeometry.to_json); needs --torque and --speed")
    g.add_argument("--torque", type=float, help="with --geometry: pinion torque [N m]")
    g.add_argument("--speed", type=float, help="with --geometry: pinion speed [rad/s]")
    g.add_argument("--damping", type=float, default=0.05, help="with --geometry: damping ratio")
    g.add_argument("--grade", type=int, help="with --geometry: ISO 1328-1 class of both gears "
                   "(pitch deviations drawn from it; default: perfect gears)")
    g.add_argument("--p1", nargs=4, metavar=("NAME", "LO", "HI", "N"),
                   default=["Omega", "1.2", "2.4", "25"],
                   help="first parameter (rows run along it: give it the speed): nondimensional "
                   "(Omega, Fm, zeta, kappa1, …) or SI (omega_m [rad/s]; then Fm is in N). "
                   "Default Omega 1.2 2.4 25")
    g.add_argument("--p2", nargs=4, metavar=("NAME", "LO", "HI", "N"),
                   default=["Fm", "0.2", "2.0", "10"],
                   help="second parameter (default Fm 0.2 2.0 10)")
    g.add_argument("--ics", type=int, default=256, help="random initial states per point")
    g.add_argument("--seeds", type=int, default=4,
                   help="seeds per attractor from the previous point")
    _add_step_tol(g)
    g.add_argument("--min-basin-stability", dest="min_basin_stability", type=float, default=0.9,
                   help="safe: the smooth motion's basin stability at least this (default 0.9)")
    g.add_argument("--max-amplitude", dest="max_amplitude", type=float,
                   help="safe: the smooth motion's DTE amplitude at most this (units of b)")
    g.add_argument("--max-impacts", dest="max_impacts", type=float,
                   help="safe: no attractor at the point with more back-side impacts per mesh")
    g.add_argument("--out", default="gearjax-map", help="output folder (rows kept in OUT/rows)")
    g.add_argument("--scheduler", help="run the rows on a Dask cluster: the scheduler's address "
                   "(tcp://host:8786) or its scheduler file (.json); needs gearjax[distributed]")


def _runup_parser(sub):
    """``gearjax runup``'s options."""
    g = sub.add_parser("runup", help="run-ups at finite rates over the quasi-static sweep: data "
                       "(runup_*.npz, sweep.npz), runup.png and summary.txt")
    _add_format(g, sub)
    g.add_argument("--config", help=_CONFIG_HELP)
    g.add_argument("--preset", default="perfect_p2", help="preset name (default: perfect_p2)")
    g.add_argument("--start", type=float, default=1.5, help="Omega at the start (default 1.5)")
    g.add_argument("--stop", type=float, default=2.2, help="Omega at the end (default 2.2)")
    g.add_argument("--rates", type=float, nargs="+", default=[1e-4, 3e-5],
                   help="rates dΩ/dτ (default 1e-4 3e-5)")
    g.add_argument("--sweep-step", dest="sweep_step", type=float, default=0.02,
                   help="spacing of the quasi-static sweep (default 0.02)")
    g.add_argument("--out", default="gearjax-runup", help="output folder")


def _parser():
    """(The ``gearjax`` parser, its subparsers' action: ``sub.choices`` has one per command)."""
    parser = argparse.ArgumentParser(prog="gearjax",
                                     description="Spur gear pair nonlinear dynamics")
    sub = parser.add_subparsers(dest="command", required=True)
    # the order of `gearjax --help`
    for add in (_demo_parser, _bifurcation_parser, _basins_parser, _fit_parser, _diagnose_parser,
                _continue_parser, _dendrogram_parser, _map_parser, _runup_parser):
        add(sub)
    return parser, sub


def _parse(argv=None):
    """The parsed command line, with each option's argparse action (``_actions``) and the
    options given on the command line (``_given``) for the config files' checks."""
    parser, sub = _parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    sp = sub.choices[args.command]
    args._actions = {a.dest: a for a in sp._actions}
    args._given = _given_options(argv)
    return args


def main(argv=None) -> int:
    args = _parse(argv)
    try:
        if args.command == "continue":
            return _continue_cmd(args)
        if args.command == "dendrogram":
            return _dendrogram_cmd(args)
        if args.command == "map":
            return _map_cmd(args)
        if args.command == "runup":
            return _runup_cmd(args)
        if args.command == "fit":
            return _fit_cmd(args)
        if args.command == "diagnose":
            return _diagnose_cmd(args)
        if args.command == "basins":
            return _basins_cmd(args)
        if args.command == "bifurcation":
            return _bifurcation_cmd(args)
        if args.command == "demo":
            return _demo(args)
    except ValueError as exc:
        print(f"gearjax: error: {exc}", file=sys.stderr)
        return 2
    return 1


def run(argv=None) -> None:
    """The ``gearjax`` command: `main`, then exit with its status. A background thread
    still running (the tangent program compiled ahead of need, the demo's fit after an
    error or Ctrl-C) is abandoned cleanly (`_background.exit_now`) instead of being waited
    for or aborting the interpreter's teardown."""
    from .._core import background as _background

    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if not isinstance(exc.code, (int, type(None))):
            print(exc.code, file=sys.stderr)
    except KeyboardInterrupt:
        print("gearjax: interrupted", file=sys.stderr)
        code = 130
    except BaseException:  # noqa: BLE001 (reported, then the same exit as Python's)
        import traceback

        traceback.print_exc()
        code = 1
    _background.exit_now(code)
    sys.exit(code)


if __name__ == "__main__":
    run()
