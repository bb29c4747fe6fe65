"""The helpers the analyses share: parameter values, the progress bar, the description of a
system in result datasets, the version, one solver for several values.

This is the one internal module whose names the analyses import from one another (the
`equinox.internal` of gearjax's analyses); a helper used by one module stays private in it.
"""

from __future__ import annotations

import dataclasses
import json
import sys

import numpy as np


def check_values(values):
    """The parameter values as a flat float array: non-empty and finite, or a ValueError."""
    vals = np.asarray(values, dtype=float).reshape(-1)
    if vals.size == 0:
        raise ValueError("values is empty: give at least one parameter value")
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"values must be finite; got {vals[~np.isfinite(vals)][:3]}")
    return vals


class Progress:
    """A progress bar (tqdm) on stderr with the time elapsed and left, for ``total`` items;
    shown when ``enabled`` and stderr is a terminal or a Jupyter kernel runs (a widget
    there), silent otherwise (a log file, CI). ``GEARJAX_PROGRESS=1`` forces it on, ``0``
    off."""

    def __init__(self, total, label, enabled):
        import os

        self.total, self.done = int(total), 0
        self.bar = None
        force = os.environ.get("GEARJAX_PROGRESS")
        show = enabled and force != "0" and (
            force == "1" or sys.stderr.isatty() or "ipykernel" in sys.modules)
        if show:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.total, desc=label, file=sys.stderr, mininterval=0.5,
                            dynamic_ncols=True, leave=True)

    def step(self, k=1):
        self.done += k
        if self.bar is not None:
            self.bar.update(k)
            if self.done >= self.total:
                self.close()

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def common_solver(models, solver):
    """The one solver that serves every model (`_systems.base.common_solver`)."""
    from .._systems.base import common_solver as one

    return one(models, solver)


def describe(system):
    """A JSON description of ``system`` (its type and fields) for result datasets."""
    fields = {}
    for f in dataclasses.fields(system):
        val = getattr(system, f.name)
        try:
            arr = np.asarray(val, dtype=float)
            fields[f.name] = arr.tolist()
        except (TypeError, ValueError):
            fields[f.name] = str(val)
    return json.dumps({"type": type(system).__name__, "fields": fields})


def version():
    """The gearjax version that computes a result."""
    from .._version import __version__

    return __version__
