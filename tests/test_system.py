"""A new system is one subclass of `gj.AbstractSystem` (issue 23): a linear 2-DOF forced
chain with a 4-d state, written here in about 40 lines, runs through the analyses and is
checked against its closed forms — the periodic steady state (the forced response: the
one attractor, from every state, at every parameter value), the Floquet multipliers (the
eigenvalues of exp(A T)), the Lyapunov exponents (the real parts of the eigenvalues of A)
and a branch of steady states in the forcing amplitude — through classification, shooting,
Floquet, Lyapunov, continuation, a bifurcation diagram, a sweep, basin fractions, a basin
slice and tracking. The package has no import cycles."""

import ast
import json
import os

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla

import gearjax as gj


class Chain(gj.AbstractSystem):
    """Two masses: springs k1 to ground and kc between, damping c·K, mass 1 forced by
    F cos(Ω t). y = (x1, x2, v1, v2), y' = A y + b cos(Ω t); one step = one forcing period,
    integrated exactly (matrix exponential about the periodic steady state)."""

    k1: float = 1.0
    kc: float = 1.5
    c: float = 0.1
    F: float = 1.0
    Omega: float = eqx.field(static=True, default=1.3)

    @property
    def dim(self):
        return 4

    @property
    def step_time(self):
        return 2 * jnp.pi / self.Omega

    def matrices(self):
        K = jnp.array([[self.k1 + self.kc, -self.kc], [-self.kc, self.k1 + self.kc]])
        A = jnp.block([[jnp.zeros((2, 2)), jnp.eye(2)], [-K, -self.c * K]])
        return A, jnp.array([0.0, 0.0, self.F, 0.0])

    def steady(self):
        """y_p(0) of the periodic response y_p(t) = Re[z e^{iΩt}], z = (iΩ − A)⁻¹ b."""
        A, b = self.matrices()
        return jnp.linalg.solve(1j * self.Omega * jnp.eye(4) - A, b.astype(complex)).real

    def step(self, y, k):
        A, _ = self.matrices()
        yp = self.steady()
        return jax.scipy.linalg.expm(A * self.step_time) @ (y - yp) + yp, jnp.asarray(0)


def _closed_form(s):
    A, _ = (np.asarray(m) for m in s.matrices())
    T = 2 * np.pi / s.Omega
    return A, np.asarray(s.steady()), np.linalg.eigvals(sla.expm(A * T)), T


S = Chain()
Y0 = jnp.array([0.3, 0.0, 0.0, 0.1])


def test_a_subclass_that_leaves_an_abstract_method_out_fails_at_construction():
    class NoStep(gj.AbstractSystem):
        @property
        def dim(self):
            return 3

        @property
        def step_time(self):
            return 1.0

    with pytest.raises(TypeError, match="step"):
        NoStep()


def test_bad_input_names_the_dimension_and_the_parameters():
    with pytest.raises(ValueError,
                       match=r"y0 must be a state of Chain \(dimension 4\).*got shape \(2,\)"):
        gj.classify(S, np.zeros(2))
    with pytest.raises(ValueError,
                       match=r"unknown param 'k2' for Chain; allowed: \['k1', 'kc', 'c', 'F'\]"):
        gj.with_parameter(S, "k2", 1.0)
    assert gj.parameter_names(S) == ["k1", "kc", "c", "F"]
    assert gj.with_parameter(S, "F", 2.0).F == 2.0


def test_classify_finds_the_forced_response():
    A, yp, mu, T = _closed_form(S)
    mo = gj.classify(S, Y0, n_transient=400, n_keep=16)
    assert mo.label == "P-1"
    np.testing.assert_allclose(np.asarray(mo.points)[-1], yp, atol=1e-9)


def test_shooting_and_floquet_are_the_closed_form():
    A, yp, mu, T = _closed_form(S)
    orb = gj.find_periodic_orbit(S, Y0, 1)
    assert orb.converged
    np.testing.assert_allclose(orb.y, yp, atol=1e-12)
    fl = gj.floquet(S, orb)
    got = np.sort_complex(np.asarray(fl.multipliers).ravel())
    np.testing.assert_allclose(got, np.sort_complex(mu), atol=1e-10)
    assert bool(np.all(fl.stable))


def test_lyapunov_spectrum_is_the_real_parts_of_the_eigenvalues():
    A, yp, mu, T = _closed_form(S)
    exact = np.sort(np.linalg.eigvals(A).real)[::-1]  # each real part twice
    L = gj.lyapunov_spectrum(S, Y0, 400)
    assert L.exponents.shape == (4,)
    # the QR-iteration rate over 400 periods (tests/test_lyapunov_qr.py): a few 1e-4
    np.testing.assert_allclose(L.exponents, exact, atol=1e-3)
    np.testing.assert_allclose(L.exponents.sum(), np.trace(A), atol=1e-8)


def test_continuation_follows_the_steady_state_in_the_forcing():
    br = gj.continue_orbit(S, gj.find_periodic_orbit(S, Y0, 1), "F", 2.0, ds=0.2, ds_max=0.5)
    assert br.attrs["stop_reason"] == "stop reached" and br.sizes["dim"] == 4
    for F, y in zip(br.param.values, br.y.values):
        np.testing.assert_allclose(y, np.asarray(Chain(F=float(F)).steady()), atol=1e-9)
    assert np.all(br.stable.values) and br.attrs["system"] == "Chain"


FS = [1.0, 1.1, 1.2]
ICS = np.random.default_rng(0).normal(size=(6, 4))


def _steady(F):
    return np.asarray(Chain(F=float(F)).steady())


def test_bifurcation_diagram_and_sweep_have_the_forced_response_everywhere():
    ds = gj.bifurcation(S, "F", FS, ics=ICS, n_transient=300, n_keep=4)
    assert ds["y"].shape == (3, 6, 4, 4) and list(ds["state"].values) == ["y0", "y1", "y2", "y3"]
    assert (ds["label"].values == "P-1").all()
    for i, F in enumerate(FS):
        np.testing.assert_allclose(ds["y"].values[i], np.broadcast_to(_steady(F), (6, 4, 4)),
                                   atol=1e-9)
    sw = gj.sweep(S, "F", FS, y0=ICS[0], n_transient=300, n_keep=4)
    assert (sw["label"].values == "P-1").all() and json.loads(sw.attrs["hysteresis"]) == []
    for i, F in enumerate(FS):
        np.testing.assert_allclose(sw["y"].values[:, i], np.broadcast_to(_steady(F), (2, 4, 4)),
                                   atol=1e-9)


def test_basin_fractions_slice_and_tracking_find_the_one_attractor():
    fr = gj.basin_fractions(S, ICS, max_meshes=600)
    assert fr.sizes["attractor"] == 1 and float(fr["fraction"][0]) == 1.0
    np.testing.assert_allclose(fr["points"].values[0, 0], _steady(1.0), atol=1e-6)
    yp = _steady(1.0)
    b = gj.basins(S, x=(-1.0, 1.0, 5), v=(-1.0, 1.0, 4), plane=("y0", "y2"), fixed=yp,
                  max_meshes=600)
    assert b["basin"].shape == (4, 5) and (b["basin"].values == 0).all()
    assert json.loads(b.attrs["plane"]) == [0, 2] and b["x"].attrs["long_name"] == "y0"
    np.testing.assert_allclose(b["points"].values[0, 0], yp, atol=1e-6)
    tr = gj.track_attractors(S, "F", FS, ics=ICS, seeds=0, max_meshes=600)
    assert tr.sizes["attractor"] == 1 and tr["present"].values.all()
    np.testing.assert_allclose(tr["fraction"].values[:, 0], 1.0)
    for i, F in enumerate(FS):
        np.testing.assert_allclose(tr["points"].values[i, 0, 0], _steady(F), atol=1e-6)
    with pytest.raises(ValueError, match=r"method='cell' maps the whole state space.*4 dimensions"):
        gj.basins(S, x=(-1.0, 1.0, 5), v=(-1.0, 1.0, 4), method="cell")
    with pytest.raises(ValueError, match=r"plane must be two different state coordinates"):
        gj.basins(S, x=(-1.0, 1.0, 5), v=(-1.0, 1.0, 4), plane=(1, 1))


def _forced_chain(**kw):
    """The chain as a `gj.ForcedSystem`: y' = A y + b cos(Ω t), the same A, b and Ω."""
    A, b = S.matrices()
    return gj.ForcedSystem(lambda t, y, a: A @ y + b * jnp.cos(S.Omega * t), S.step_time,
                           None, steps_per_period=64, name="chain", **kw)


def test_forced_system_takes_its_dimension_from_the_field():
    # issue 34: without dim=, a 4-d field was taken for 2-d and basin_fractions answered
    # "ics must be an array of initial states (B, 2)"
    fs = _forced_chain()
    assert fs.dim == 4 and fs.describe()["state_dim"] == 4
    fr = gj.basin_fractions(fs, ICS, max_meshes=600)
    assert fr.sizes["attractor"] == 1 and float(fr["fraction"][0]) == 1.0
    np.testing.assert_allclose(fr["points"].values[0, 0], _steady(1.0), atol=1e-8)
    mo = gj.classify(fs, ICS[0], n_transient=400, n_keep=16)
    assert mo.label == "P-1"
    np.testing.assert_allclose(np.asarray(mo.points)[-1], _steady(1.0), atol=1e-9)
    with pytest.raises(ValueError, match=r"y0 must be a state of ForcedSystem \(dimension 4\)"):
        gj.classify(fs, np.zeros(2))
    # dim= overrides and is checked against the field
    assert _forced_chain(dim=4).dim == 4
    with pytest.raises(ValueError, match=r"dim=2 does not fit the field: for a state y of "
                                         r"shape \(2,\) field\(t, y, args\) raises TypeError"):
        _forced_chain(dim=2)
    with pytest.raises(ValueError, match=r"dim must be None \(inferred from the field\) or an "
                                         r"integer >= 1, got 0"):
        _forced_chain(dim=0)
    # a field of any length (elementwise) keeps any dimension; one of none is refused
    assert gj.ForcedSystem(lambda t, y, a: -y + jnp.cos(t), 1.0).dim is None
    with pytest.raises(ValueError, match=r"field: the state dimension cannot be inferred.*"
                                         r"give dim="):
        gj.ForcedSystem(lambda t, y, a: jnp.outer(y, y), 1.0)


def _package_files(root):
    """{module: path}, dotted names relative to the package ("" is its front door)."""
    files = {}
    for dirpath, _, names in os.walk(root):
        for f in names:
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(dirpath, f), root)[:-3].replace(os.sep, ".")
                files[rel.removesuffix(".__init__") if rel != "__init__" else ""] = \
                    os.path.join(dirpath, f)
    return files


def _import_graph(root):
    """({module: the package's modules it imports}, {module: the private names it reaches
    through the front door}). Read from the modules' code at any depth: relative imports,
    absolute ones (``import gearjax``, ``from gearjax._x import y``) and attribute chains
    through a name bound to a module of the package (``gj._analyses.common.Progress``
    depends on ``_analyses.common``, and reaches ``_analyses`` through the front door)."""
    files = _package_files(root)

    def module_of(parts):  # the longest prefix of parts that is a module of the package
        for n in range(len(parts), 0, -1):
            if ".".join(parts[:n]) in files:
                return ".".join(parts[:n])
        return ""

    mods, reach = {}, {}
    for mod, path in files.items():
        pkg = mod.split(".") if path.endswith("__init__.py") else mod.split(".")[:-1]
        pkg = [p for p in pkg if p]
        tree = ast.parse(open(path).read())
        deps, bound, inner = set(), {}, set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg[: len(pkg) - (node.level - 1)]
                elif node.module == "gearjax" or node.module.startswith("gearjax."):
                    base = []
                else:
                    continue
                base = base + [p for p in (node.module or "").split(".")
                               if p][0 if node.level else 1:]
                for a in node.names:  # `from .x import y`: y may be a module of x
                    sub = ".".join(base + [a.name])
                    deps.add(sub if sub in files else ".".join(base))
                    if sub in files:
                        bound[a.asname or a.name] = sub
            elif isinstance(node, ast.Import):
                for a in node.names:
                    parts = a.name.split(".")
                    if parts[0] == "gearjax":
                        deps.add(".".join(parts[1:]))
                        # `import gearjax.x` binds gearjax; `import gearjax.x as y` binds x
                        bound[a.asname or "gearjax"] = ".".join(parts[1:]) if a.asname else ""
            elif isinstance(node, ast.Attribute):
                inner.add(id(node.value))
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and id(node) not in inner:
                chain = []
                while isinstance(node, ast.Attribute):
                    chain.insert(0, node.attr)
                    node = node.value
                if isinstance(node, ast.Name) and node.id in bound:
                    start = bound[node.id]
                    parts = (start.split(".") if start else []) + chain
                    deps.add(module_of(parts))
                    private = [p for p in chain if p.startswith("_") and not p.endswith("__")]
                    if start == "" and private:
                        reach.setdefault(mod, set()).add(f"{node.id}." + ".".join(chain))
        mods[mod] = deps - {mod}
    return mods, reach


def _imports(root):
    """{module: the package's modules it imports (at any depth of its code)}, dotted names
    relative to the package ("" the front door), from the modules' own import statements
    and the attribute chains through the names they bind (see `_import_graph`)."""
    return _import_graph(root)[0]


def test_the_package_has_no_import_cycles():
    mods, reach = _import_graph(os.path.dirname(gj.__file__))
    # the package's front door imports everything; above it only the command line and the
    # demo (gearjax._io) import it, and through it they reach public names only
    assert len(mods[""]) > 15
    importers = {m for m, d in mods.items() if "" in d}
    assert importers and all(m.startswith("_io.") for m in importers), importers
    assert not importers & mods[""], importers & mods[""]
    assert reach == {}, f"private names reached through the front door: {reach}"
    # gearjax.internal re-exports the names the design layer builds on: above it, and no
    # module of the package imports it
    layers = ["_core", "_systems", "_analyses", "_identification", "_design", "internal",
              "presets", "plot", "_io"]
    assert "internal" in mods and not [m for m, d in mods.items() if "internal" in d]
    rank = {m: next((i for i, n in enumerate(layers) if m.startswith(n)), len(layers))
            for m in mods if m}
    for m, deps in mods.items():  # a layer imports only from the layers below it (or its own)
        for d in deps:
            if m and d in rank and not d.endswith("_version"):
                assert rank[d] <= rank[m], f"{m} imports {d}"
    state = {}

    def visit(m, path):
        state[m] = "open"
        for d in sorted(mods.get(m, ())):
            assert state.get(d) != "open", f"import cycle: {' -> '.join(path + [d])}"
            if d in mods and d not in state:
                visit(d, path + [d])
        state[m] = "done"

    for m in sorted(mods):
        if m not in state:
            visit(m, [m])


def test_the_import_graph_reads_absolute_imports_and_attribute_chains(tmp_path):
    pkg = tmp_path / "gearjax"
    (pkg / "_core").mkdir(parents=True)
    (pkg / "_io").mkdir()
    for f in ("__init__.py", "_core/__init__.py", "_core/engine.py", "_io/__init__.py"):
        (pkg / f).write_text("")
    (pkg / "_io" / "cli.py").write_text(
        "def main():\n"
        "    import gearjax as gj\n"
        "    from gearjax._core import engine\n"
        "    from gearjax import _core as core\n"
        "    return gj._core.engine.OK, gj.__version__, gj.basins, engine.OK, core.engine\n")
    mods, reach = _import_graph(str(pkg))
    assert mods["_io.cli"] == {"", "_core", "_core.engine"}
    assert reach == {"_io.cli": {"gj._core.engine.OK"}}
