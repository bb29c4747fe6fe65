"""House rules the suite enforces (STYLE.md): no function of the package is longer than
80 lines of code, outside the short exemption list below, each with its reason."""

import ast
import io
import os
import tokenize

import jax.numpy as jnp
import numpy as np
import pytest

import gearjax as gj

MAX_LINES = 80

# (file relative to the package, function): exempt with everything nested in it
EXEMPT = {
    # the engine's substep is one lax.while_loop body (the kink search, the step and its
    # event bookkeeping over a shared carry); split into functions it would pass the carry
    # through several signatures for no reader's gain (docs/engine.md describes its steps)
    ("_core/engine.py", "_substep"),
}

_NOT_CODE = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
             tokenize.ENDMARKER, tokenize.ENCODING}


def code_lines(source):
    """The line numbers holding code tokens, docstrings excluded (comments and blank lines
    hold none)."""
    lines = set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type not in _NOT_CODE:
            lines.update(range(tok.start[0], tok.end[0] + 1))
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            first = node.body[0] if node.body else None
            if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
                    and isinstance(first.value.value, str)):
                lines.difference_update(range(first.lineno, first.end_lineno + 1))
    return lines


def function_lengths(source):
    """{qualified name (``outer.inner``): lines of code from its ``def`` to its end}, for
    every function at any depth (a nested function counts within its parent too)."""
    code = code_lines(source)
    out = {}

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = prefix + child.name
                out[name] = sum(child.lineno <= n <= child.end_lineno for n in code)
                visit(child, name + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")
            else:
                visit(child, prefix)

    visit(ast.parse(source), "")
    return out


def _too_long(root):
    found = {}
    for dirpath, _, names in os.walk(root):
        for f in sorted(names):
            if not f.endswith(".py"):
                continue
            path = os.path.join(dirpath, f)
            rel = os.path.relpath(path, root).replace(os.sep, "/")
            with open(path, encoding="utf-8") as fh:
                lengths = function_lengths(fh.read())
            for name, n in lengths.items():
                if n > MAX_LINES and not any(rel == ef and (name == fn or name.startswith(fn + "."))
                                             for ef, fn in EXEMPT):
                    found[f"{rel}::{name}"] = n
    return found


def test_the_line_count_sees_code_only():
    src = '''
def f(x):
    """A docstring
    of three lines
    """
    # a comment

    y = (x +
         1)  # a continued line is two lines of code
    s = """a string
    that is code"""

    def g():
        return 1
    return y, s, g


class A:
    """Doc."""

    def m(self):
        return 1
'''
    assert function_lengths(src) == {"f": 8, "f.g": 2, "A.m": 2}


def test_no_function_is_longer_than_80_lines_of_code():
    root = os.path.dirname(gj.__file__)
    assert _too_long(root) == {}
    # the exemptions still name functions that exist (and need it), so the list stays short
    for ef, fn in EXEMPT:
        with open(os.path.join(root, ef), encoding="utf-8") as fh:
            assert function_lengths(fh.read()).get(fn, 0) > MAX_LINES, (ef, fn)


# ---------------------------------------------------------------------------------------
# Status codes have public names, and the package compares them by name
# ---------------------------------------------------------------------------------------
def _bare_status_comparisons(source):
    """(line, text) of each comparison of a status (a name or attribute containing
    ``status``) with an integer literal."""
    def is_status(node):
        name = node.attr if isinstance(node, ast.Attribute) else getattr(node, "id", "")
        if isinstance(node, ast.Call) and node.args:  # int(x.status)
            return is_status(node.args[0])
        return "status" in name.lower()

    def is_int(node):
        return isinstance(node, ast.Constant) and type(node.value) is int

    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            if any(is_status(a) for a in sides) and any(is_int(a) for a in sides):
                found.append((node.lineno, ast.unparse(node)))
    return found


def test_status_codes_are_compared_by_name():
    assert _bare_status_comparisons("ok = int(tr.status) != 0\nbad = status == 2\n") == \
        [(1, "int(tr.status) != 0"), (2, "status == 2")]
    assert _bare_status_comparisons("ok = tr.status == gj.Status.OK\nn = len(x) == 0\n") == []
    root = os.path.dirname(gj.__file__)
    found = {}
    for dirpath, _, names in os.walk(root):
        for f in names:
            if f.endswith(".py"):
                with open(os.path.join(dirpath, f), encoding="utf-8") as fh:
                    hits = _bare_status_comparisons(fh.read())
                if hits:
                    found[os.path.relpath(os.path.join(dirpath, f), root)] = hits
    assert found == {}


def test_status_names_are_the_engines_codes():
    # the shapes of tests/test_engine.py's batch (one compile): ok, non-finite, diverged
    m = gj.presets.seed().nondim()
    rng = np.random.default_rng(5)
    ys = np.stack([rng.uniform(-2, 4, 40), rng.uniform(-1.5, 1.5, 40)], 1)
    ys[3] = [np.nan, 0.0]
    ys[5] = [1e8, 0.0]  # beyond Solver.bound (1e6)
    out = gj.iterate(m, jnp.asarray(ys), 12)
    st = np.asarray(out.status)
    assert st[3] == gj.Status.NONFINITE and st[5] == gj.Status.DIVERGED
    assert np.sum(st == gj.Status.OK) == 38
    names = gj.status_names(out.status)
    assert names.shape == (40,) and names[3] == "non-finite" and names[5] == "diverged"
    assert set(names[st == gj.Status.OK]) == {"ok"}
    # the integer values are those stored in results and saved files
    assert [(s.name, int(s), s.label) for s in gj.Status] == [
        ("OK", 0, "ok"), ("DIVERGED", 1, "diverged"), ("NONFINITE", 2, "non-finite"),
        ("EVENT_OVERFLOW", 3, "too many kinks")]
    assert gj.status_names(3) == "too many kinks" and gj.Status(1) is gj.Status.DIVERGED
    assert gj.status_names(np.array([[0, 2]], np.int32)).tolist() == [["ok", "non-finite"]]
    for bad in (4, [0, -1], "ok", 0.5):
        with pytest.raises(ValueError, match=r"codes must be status codes \(0 OK, 1 DIVERGED"):
            gj.status_names(bad)


def _unit(parts):
    """The house unit of a module of the package, given its dotted parts below ``gearjax``:
    the subpackage (``_core``, ``_systems``, ...) or the top-level module itself (``plot``,
    ``presets``, ...; ``""`` is the front door)."""
    return parts[0] if parts else ""


def _private(name):
    return name.startswith("_") and not name.endswith("__")


def _private_crossings(root):
    """[(file, line, name)]: the underscore names of one unit of the package that another
    unit reaches, read from the package's code at any depth: (1) ``from <other unit> import
    _x`` (relative or absolute, or a private module on the way); (2) ``alias._x`` (or
    ``alias.y._x``) where alias is a module or object imported from another unit; (3)
    ``gj._x`` chains through the front door (``import gearjax as gj``). Dunder names
    (``__version__``) are public."""
    modules = set()
    for dirpath, _, names in os.walk(root):
        for f in names:
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(dirpath, f), root)[:-3].split(os.sep)
                modules.add(tuple(rel[:-1] if rel[-1] == "__init__" else rel))
    found = []
    for mod in sorted(modules, key=".".join):
        is_pkg = os.path.isfile(os.path.join(root, *mod, "__init__.py"))
        path = os.path.join(root, *mod, "__init__.py") if is_pkg else \
            os.path.join(root, *mod[:-1], mod[-1] + ".py")
        rel = os.path.relpath(path, root).replace(os.sep, "/")
        own, pkg = _unit(mod), list(mod if is_pkg else mod[:-1])
        tree = ast.parse(open(path, encoding="utf-8").read())
        bound = {}  # name -> True where it is bound to something of another unit
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg[: len(pkg) - (node.level - 1)] + (node.module or "").split(".")
                elif node.module.split(".")[0] == "gearjax":
                    base = node.module.split(".")[1:]
                else:
                    continue
                base = [p for p in base if p]
                for a in node.names:
                    target = base + [a.name] if tuple(base + [a.name]) in modules else base
                    if _unit(target) == own:
                        continue
                    bound[a.asname or a.name] = True
                    names = target[1:] + ([] if target != base else [a.name])
                    found += [(rel, node.lineno, n) for n in names if _private(n)][:1]
            elif isinstance(node, ast.Import):
                for a in node.names:
                    parts = a.name.split(".")
                    if parts[0] == "gearjax":
                        target = parts[1:] if a.asname else []
                        if _unit(target) != own or not target:
                            bound[a.asname or "gearjax"] = True
                        found += [(rel, node.lineno, n) for n in parts[2:] if _private(n)][:1]
        inner = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and id(node) not in inner:
                chain, line = [], node.lineno
                while isinstance(node, ast.Attribute):
                    chain.insert(0, node.attr)
                    node = node.value
                if isinstance(node, ast.Name) and bound.get(node.id):
                    bad = [c for c in chain if _private(c)]
                    if bad:
                        found.append((rel, line, f"{node.id}." + ".".join(chain)))
    return found


def test_the_crossing_check_sees_every_kind(tmp_path):
    pkg = tmp_path / "gearjax"
    for d in ("_core", "_design", "_analyses/basins"):
        (pkg / d).mkdir(parents=True)
    for f in ("__init__.py", "_core/__init__.py", "_core/engine.py", "_analyses/__init__.py",
              "_analyses/basins/__init__.py", "_design/__init__.py", "_version.py"):
        (pkg / f).write_text("")
    (pkg / "_core" / "own.py").write_text(
        "from . import engine\nfrom .engine import _inner\nx = engine._inner\n")
    (pkg / "_design" / "op.py").write_text(
        "from .._analyses.basins import _Runner, Runner as R\n"
        "from gearjax._core import engine\n"
        "from .. import _version\n"
        "from .._version import __version__\n"
        "import gearjax._core.engine as eng\n"
        "def f():\n"
        "    import gearjax as gj\n"
        "    from gearjax._core.engine import _pow2ceil as p2\n"
        "    return (engine._iterate, eng.OK, eng._tables.x, R._check, R.run, gj.basins,\n"
        "            gj._analyses.basins.Runner, gj.__version__)\n")
    found = sorted(_private_crossings(str(pkg)))
    assert found == [
        ("_design/op.py", 1, "_Runner"), ("_design/op.py", 8, "_pow2ceil"),
        ("_design/op.py", 9, "R._check"),
        ("_design/op.py", 9, "eng._tables.x"), ("_design/op.py", 9, "engine._iterate"),
        ("_design/op.py", 10, "gj._analyses.basins.Runner")], found


def test_no_underscore_name_crosses_a_subpackage():
    found = _private_crossings(os.path.dirname(gj.__file__))
    assert not found, "underscore names across units of the package (file, line, name):\n" + \
        "\n".join(f"  {f}:{n}: {name}" for f, n, name in sorted(found))


def test_the_internal_api_is_documented_and_re_exports_the_layers_names():
    import inspect
    import sys

    import gearjax.internal as internal
    from gearjax._core import engine

    names = [n for n in vars(internal) if not n.startswith("_")]
    assert len(names) > 40 and "may change between minor versions" in internal.__doc__
    page = open(os.path.join(os.path.dirname(__file__), "..", "docs", "api", "internal.md"),
                encoding="utf-8").read()
    for n in names:  # each: described in the module's text, the very object of its own module
        obj = getattr(internal, n)
        assert f"`{n}`" in internal.__doc__, n
        if inspect.isclass(obj) or inspect.isfunction(obj):
            assert obj.__module__.startswith("gearjax._"), (n, obj.__module__)
            assert getattr(sys.modules[obj.__module__], n) is obj, n
            assert inspect.getdoc(obj), f"{n} has no docstring"
            assert f"::: gearjax.internal.{n}\n" in page, f"{n} is not on docs/api/internal.md"
    assert set(engine.__internal__) <= set(names)
    assert gj.internal is internal
