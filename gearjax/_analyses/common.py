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

from .._systems.base import as_system
from .._systems.base import common_solver as common_solver  # (re-exported for the analyses)
from .._systems.capabilities import contact_columns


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


def initial_states(ics, sys, *, default=None, rng_seed: int = 0, finite: bool = False):
    """The initial states (B, d) of a batch analysis: ``ics`` random ones (the system's
    `random_states`; ``default`` of them for None) where a count is allowed (``default``
    given), or the array given, checked against the system's dimension (2 for a system of
    any dimension, which says another with ``dim=``) and, with ``finite``, refused if it
    holds NaN or infinity."""
    if ics is None and default is not None:
        ics = default
    counts = default is not None
    if counts and isinstance(ics, (int, np.integer)) and not isinstance(ics, bool):
        if ics < 1:
            raise ValueError(f"ics must be >= 1 initial conditions, got {ics}")
        return np.asarray(sys.random_states(int(ics), rng_seed), dtype=float)
    arr = np.asarray(ics, dtype=float)
    d = sys.dim if sys.dim is not None else 2
    if arr.ndim != 2 or arr.shape[1] != d or len(arr) < 1:
        what = "a number of random states or an array" if counts else "an array of initial states"
        raise ValueError(f"ics must be {what} (B, {d}); got shape {arr.shape}"
                         + ("" if sys.dim is not None else "; a system of another dimension "
                            "says so with dim="))
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError("ics must be finite (no NaN or infinity)")
    return arr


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


class ChunkStore:
    """Finished chunks of a long run, kept in ``directory`` so that a rerun resumes: one file
    per chunk (``chunk_0000<suffix>``, written atomically by the caller's ``write``), and a
    ``settings.json`` holding the run's settings ``key``. A directory written with other
    settings is refused (a ValueError naming it); ``directory=None`` keeps nothing. The one
    resume helper of the library (`gj.basins`) and the command line."""

    def __init__(self, directory, key: str, suffix: str = ".npz", what: str = "chunks",
                 instead: str = "a new directory"):
        from pathlib import Path

        self.dir = None if directory is None else Path(directory)
        self.suffix = suffix
        if self.dir is None:
            return
        self.dir.mkdir(parents=True, exist_ok=True)
        sfile = self.dir / "settings.json"
        if sfile.exists():
            if sfile.read_text() != key:
                raise ValueError(f"directory {str(self.dir)!r} holds {what} of a run with other "
                                 f"settings; allowed: the same settings (to resume), or {instead} "
                                 "for different settings")
        else:
            sfile.write_text(key)

    def path(self, c: int):
        return None if self.dir is None else self.dir / f"chunk_{c:04d}{self.suffix}"

    def read(self, c: int, load):
        """``load(path)`` of chunk c, or None if it is not finished (or nothing is kept)."""
        p = self.path(c)
        return None if p is None or not p.exists() else load(p)

    def write(self, c: int, save):
        """``save(tmp)`` to a temporary file, then moved onto chunk c's file in one step (a
        run stopped mid-write leaves no half chunk)."""
        p = self.path(c)
        if p is not None:
            tmp = p.with_name(p.stem + ".tmp" + self.suffix)
            save(tmp)
            tmp.replace(p)


def result_attrs(kind: str, system, *, complete: bool = True, prepared=None, **attrs) -> dict:
    """The attributes every result dataset carries, then the result's own ``attrs``: its
    ``kind``, the ``system`` that computed it (`describe`: type and fields, JSON), the
    prepared system's ``state`` (dimension, state names and units, time unit, combination
    period: `AbstractSystem.describe`, JSON), the ``gearjax`` version and ``complete``
    (0 for a run interrupted before its end). The one place result datasets get them.
    ``system`` may be given already described (its JSON string), with the ``prepared``
    system for the state."""
    try:
        state = json.dumps(as_system(system if prepared is None else prepared).describe())
    except Exception:  # noqa: BLE001 (a description must never stop a run)
        state = "{}"
    desc = system if isinstance(system, str) else describe(system)
    return {"kind": kind, "system": desc, "state": state, "gearjax": version(),
            "complete": int(complete), **attrs}


def check_step_tol(step_tol):
    """``step_tol``: None or a positive finite number (the automatic fixed step's target)."""
    import math

    if step_tol is None:
        return None
    if isinstance(step_tol, bool) or not isinstance(step_tol, (int, float, np.floating)) or \
            not math.isfinite(float(step_tol)) or not step_tol > 0:
        raise ValueError(f"step_tol must be None (the system's own solver) or a positive number "
                         f"(relative accuracy of the period map), got {step_tol!r}")
    return float(step_tol)


def contact_vars(system, contact, dims) -> dict:
    """The contact statistics ``contact`` (…, 3C) as dataset variables, one a column, named
    by the system's clearances (`contact_columns`): ``contact_forward``, ``contact_lost``,
    ``contact_back`` for the gear mesh (and NaN for a system without clearances),
    ``contact_<clearance>.<column>`` for several clearances."""
    contact = np.asarray(contact, float)
    names = contact_columns(system)
    if contact.shape[-1] != len(names):  # (NaN padding of a system without clearances)
        contact = np.full(contact.shape[:-1] + (len(names),), np.nan)
    return {f"contact_{n}": (dims, contact[..., i]) for i, n in enumerate(names)}
