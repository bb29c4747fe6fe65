"""House rules the suite enforces (STYLE.md): no function of the package is longer than
80 lines of code, outside the short exemption list below, each with its reason."""

import ast
import io
import os
import tokenize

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
