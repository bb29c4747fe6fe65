"""`gj.RunnerSettings`: the knobs of the basins' early-stopping brute force in one frozen
object, taken by every function that runs it (`gj.basins`, `gj.basin_fractions`,
`gj.track_attractors`, `gj.operating_map`, `gj.tolerance_study`, `gj.shock_robustness`,
`gj.recovery_time`), and `settings_from`, the one place the functions' flat keywords of
before are read (with a DeprecationWarning naming the replacement).
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from typing import Any

import numpy as np

__all__ = ["RunnerSettings", "settings_from"]


def _integral(value):
    """An integer, or a float of integral value (as the functions took them before)."""
    if isinstance(value, (float, np.floating)) and math.isfinite(value) and value == int(value):
        return int(value)
    return value


def _count(name, value, minimum):
    value = _integral(value)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"RunnerSettings.{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _positive(name, value, what="state units"):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(value)) or not value > 0:
        raise ValueError(f"RunnerSettings.{name} must be a positive number ({what}), got "
                         f"{value!r}")
    return float(value)


def _stop_after(value):
    try:
        sa = tuple(_integral(s) for s in value)
        ok = len(sa) == 2 and all(not isinstance(s, bool) and isinstance(s, (int, np.integer))
                                  and s >= 1 for s in sa)
    except TypeError:
        ok = False
    if not ok:
        raise ValueError("RunnerSettings.stop_after must be two integers >= 1 (attractor hits, "
                         f"basin hits), got {value!r}")
    return tuple(int(s) for s in sa)


def _step_tol(value):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(value)) or not value > 0:
        raise ValueError("RunnerSettings.step_tol must be None (the system's own solver) or a "
                         "positive number (relative accuracy of the period map), got "
                         f"{value!r}")
    return float(value)


@dataclasses.dataclass(frozen=True)
class RunnerSettings:
    """The settings of the basins' early-stopping brute force (docs/basins.md, "Runner
    settings"), one frozen object for every function that runs it.

    ``gj.basins(m, settings=gj.RunnerSettings(discover_meshes=200, n_keep=128))``; the
    knobs changed most, ``section``, ``max_meshes`` and ``step_tol``, are also plain
    keywords of those functions, with the same defaults (a keyword set to another value
    than its default wins over a field left at its default; two different values, one in
    each place, are refused). Each field is checked when the object is made (a
    ValueError naming the field, the value and what is allowed); checks that need the
    system (``n_keep`` >= 2 r) run when a function resolves the settings for its system.
    Results record the settings they ran with in ``attrs["runner_settings"]``
    (`RunnerSettings.from_attrs` reads them back).

    **Fields:**
    - ``section``: ``"macro"`` (the map of r meshes) or ``"micro"`` (one mesh per step).
    - ``start``: the mesh index (phase of the combination cycle) at which the initial
      states are given, >= 0.
    - ``batch``: trajectories advanced together on the device (None: from the number of
      states, 256–4096).
    - ``max_meshes``: a trajectory with no verdict after this many meshes is unresolved.
    - ``discover_meshes``: meshes after which an unstopped trajectory is classified as a
      candidate attractor (and again every as many meshes).
    - ``stop_after``: (consecutive section steps in cells of one attractor, in basin
      cells of one fate) before a trajectory stops.
    - ``n_keep``: micro points classified per candidate (None: max(64, 4 r), as
      `gj.classify`; at least 2 r).
    - ``match_tol``: section point sets closer than this (Hausdorff, state units) are the
      same attractor.
    - ``chaos_steps``: section steps collected for a chaotic or QP candidate (>= 16).
    - ``lyapunov_meshes``: meshes of λ_max for a candidate without a period (>= 20).
    - ``attractor_cell``: the cell (state units) of the grid that marks the points of
      periodic attractors.
    - ``cell``: the cell (state units) of the fate grid over the states' bounding box
      (`gj.basin_fractions`, `gj.track_attractors`, `gj.operating_map`,
      `gj.tolerance_study`, the shocks); `gj.basins` uses its basin grid instead.
    - ``step_tol``: the automatic fixed step of a smooth `gj.ForcedSystem` (see
      `gj.basins`); None: the system's own solver.
    """

    section: str = "macro"
    start: int = 0
    batch: int | None = None
    max_meshes: int = 3000
    discover_meshes: int = 100
    stop_after: tuple[int, int] = (2, 4)
    n_keep: int | None = None
    match_tol: float = 0.05
    chaos_steps: int = 256
    lyapunov_meshes: int = 512
    attractor_cell: float = 0.01
    cell: float = 0.02
    step_tol: float | None = 1e-9

    def __post_init__(self):
        if self.section not in ("macro", "micro"):
            raise ValueError(f"RunnerSettings.section must be one of ['macro', 'micro'], got "
                             f"{self.section!r}")
        norm = dict(
            start=_count("start", self.start, 0),
            batch=None if self.batch is None else _count("batch", self.batch, 1),
            max_meshes=_count("max_meshes", self.max_meshes, 1),
            discover_meshes=_count("discover_meshes", self.discover_meshes, 1),
            stop_after=_stop_after(self.stop_after),
            n_keep=None if self.n_keep is None else _count("n_keep", self.n_keep, 2),
            match_tol=_positive("match_tol", self.match_tol),
            chaos_steps=_count("chaos_steps", self.chaos_steps, 16),
            lyapunov_meshes=_count("lyapunov_meshes", self.lyapunov_meshes, 20),
            attractor_cell=_positive("attractor_cell", self.attractor_cell),
            cell=_positive("cell", self.cell),
            step_tol=_step_tol(self.step_tol))
        for k, v in norm.items():  # plain Python numbers: equal after a JSON round trip
            object.__setattr__(self, k, v)

    def replace(self, **changes) -> RunnerSettings:
        """A copy with ``changes`` (checked as a new object is)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """The fields as a dict of plain values (``stop_after`` a list)."""
        d = dataclasses.asdict(self)
        d["stop_after"] = list(d["stop_after"])
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> RunnerSettings:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"RunnerSettings has no field(s) {unknown}; allowed: {sorted(names)}")
        kw: dict[str, Any] = {k: (tuple(v) if k == "stop_after" else v) for k, v in d.items()}
        return cls(**kw)

    @classmethod
    def from_json(cls, text: str) -> RunnerSettings:
        return cls.from_dict(json.loads(text))

    @classmethod
    def from_attrs(cls, attrs) -> RunnerSettings:
        """The settings a result ran with, from its ``attrs["runner_settings"]`` (a dataset
        or its attrs)."""
        attrs = getattr(attrs, "attrs", attrs)
        if "runner_settings" not in attrs:
            raise ValueError("attrs hold no 'runner_settings' (a result of gj.basins, "
                             "gj.basin_fractions, gj.track_attractors, gj.operating_map, "
                             "gj.tolerance_study or the shocks records them)")
        return cls.from_json(attrs["runner_settings"])


_FIELDS = tuple(f.name for f in dataclasses.fields(RunnerSettings))
_DEFAULTS = {f.name: f.default for f in dataclasses.fields(RunnerSettings)}


def settings_from(settings, legacy, fn, allowed=_FIELDS, **keywords) -> RunnerSettings:
    """The settings function ``fn`` runs with: ``settings`` (None: the defaults), the
    plain ``keywords`` (``section``, ``max_meshes``, ``step_tol``: at its default, a
    keyword leaves the settings' value) and
    the flat keywords of before in ``legacy`` (those of ``allowed``; a DeprecationWarning
    naming the replacement). A flat keyword together with ``settings``, or a plain keyword
    that contradicts a field the settings changed, is a ValueError; a keyword the function
    never took is a TypeError, as Python gives it."""
    if settings is not None and not isinstance(settings, RunnerSettings):
        raise ValueError(f"settings must be a gj.RunnerSettings or None, got "
                         f"{type(settings).__name__}")
    for k in legacy:
        if k not in allowed:
            raise TypeError(f"{fn}() got an unexpected keyword argument {k!r}")
    if legacy and settings is not None:
        raise ValueError(f"{fn}: {', '.join(f'{k}=' for k in legacy)} given both as a keyword and "
                         "with settings=; give them in settings= only (e.g. settings="
                         f"settings.replace({', '.join(f'{k}=...' for k in legacy)}))")
    if legacy:
        warnings.warn(f"{fn}: the keyword(s) {', '.join(f'{k}=' for k in legacy)} are deprecated; "
                      f"give settings=gj.RunnerSettings({', '.join(f'{k}=...' for k in legacy)})",
                      DeprecationWarning, stacklevel=3)
    base = RunnerSettings() if settings is None else settings
    kw = dict(legacy)
    for k, v in keywords.items():
        if v == _DEFAULTS[k]:
            continue
        have = getattr(base, k)
        if have != _DEFAULTS[k] and have != v:
            raise ValueError(f"{fn}: {k}={v!r} contradicts settings.{k}={have!r}; give one")
        kw[k] = v
    return dataclasses.replace(base, **kw) if kw else base
