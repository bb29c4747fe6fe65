"""The status of a trajectory: one integer code per trajectory of a batch, and its names.

Inside a batch a failure is a status, never an exception: the engine marks a trajectory
that diverges, turns non-finite or meets more kinks than it can hold in one substep, and
keeps the others running. The codes are plain integers in the device programs and in the
results (a bifurcation dataset's ``status``, `Iterates.status`, `Section.status`, …), so a
file saved by any version reads back as the same codes; `Status` gives them names.
"""

from __future__ import annotations

import enum

import numpy as np

__all__ = ["Status", "status_names"]


class Status(enum.IntEnum):
    """The status code of a trajectory (as diffrax's ``RESULTS``): an ``int``, so it compares
    with the arrays the analyses return, ``np.asarray(out.status) == gj.Status.OK``.

    - ``OK`` = 0: the trajectory ran to the end.
    - ``DIVERGED`` = 1: |x̄| or |x̄'| went above ``Solver.bound``.
    - ``NONFINITE`` = 2: its state turned NaN or infinite.
    - ``EVENT_OVERFLOW`` = 3: more kinks in one substep than ``Solver.max_kinks`` (more
      substeps resolve it).

    A failed trajectory is NaN from the mesh where it failed onwards, and its status stays.
    ``Status(code).label`` (and `status_names` for arrays) is the plain word used in
    summaries: ``"ok"``, ``"diverged"``, ``"non-finite"``, ``"too many kinks"``.
    """

    OK = 0
    DIVERGED = 1
    NONFINITE = 2
    EVENT_OVERFLOW = 3

    @property
    def label(self) -> str:
        """The plain word for this status (as in summaries and the demo's output)."""
        return _LABELS[self]


_LABELS = {Status.OK: "ok", Status.DIVERGED: "diverged", Status.NONFINITE: "non-finite",
           Status.EVENT_OVERFLOW: "too many kinks"}


def status_names(codes):
    """The plain word of each status code (`Status.label`): a ``str`` for one code, an array
    of ``str`` of the same shape for an array of codes (a JAX or NumPy array, a list, a
    dataset's ``status`` variable).

    Raises ``ValueError`` naming a value that is no status code."""
    arr = np.asarray(codes)
    valid = [int(s) for s in Status]
    known = ", ".join(f"{int(s)} {s.name}" for s in Status)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"codes must be status codes ({known}), got {codes!r}")
    flat = arr.reshape(-1)
    bad = flat[~np.isin(flat, valid)]
    if bad.size:
        raise ValueError(f"codes must be status codes ({known}), got {bad[0].item()!r}")
    labels = np.array([s.label for s in Status])[flat.astype(int)].reshape(arr.shape)
    return str(labels) if arr.ndim == 0 else labels
