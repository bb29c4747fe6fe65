"""Saving and loading result datasets: `gj.save` / `gj.load` (``.npz`` or NetCDF-4 ``.nc``),
atomic writes, the file format recorded and checked."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .._analyses.common import version as _version

__all__ = ["save", "load", "FILE_FORMAT"]


# ---------------------------------------------------------------------------------------
# Saving
# ---------------------------------------------------------------------------------------
#: the layout of a saved result; a file of a newer layout is refused by `load`
FILE_FORMAT = 1
_BOOKKEEPING = ("gearjax_file_format", "gearjax_saved_by")


def save(ds, path, format: str | None = None) -> Path:
    """Write a result Dataset to ``path``; read it back with `gj.load`.

    - ``.npz`` (the default; any other suffix gets ``.npz`` appended): every variable and
      coordinate with its dimensions, and the attributes, as plain arrays (no pickles).
    - ``.nc``: NetCDF-4 (HDF5, through xarray's ``h5netcdf`` engine), readable by any
      xarray, netCDF or HDF5 user: ``xr.open_dataset(path)``.

    ``format`` (``"npz"`` or ``"netcdf"``) overrides the suffix. Either way the file records
    the gearjax version that wrote it and its file format, and the result's own attributes
    (the system, the settings, the version that computed it). Returns the path written."""
    path = Path(path)
    if format is None:
        format = "netcdf" if path.suffix == ".nc" else "npz"
    if format not in ("npz", "netcdf"):
        raise ValueError("format must be 'npz' or 'netcdf' (or None: from the suffix), got "
                         f"{format!r}")
    if format == "npz" and path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz")
    attrs = {**dict(ds.attrs), "gearjax_file_format": FILE_FORMAT, "gearjax_saved_by": _version()}
    if format == "netcdf":
        out = ds.copy()
        for name in list(out.data_vars) + list(out.coords):
            if out[name].dtype.kind == "O":
                out[name] = out[name].astype(str)
        out.attrs = {k: (int(v) if isinstance(v, (bool, np.bool_)) else v)
                     for k, v in attrs.items()}
        return _atomic(path, lambda tmp: out.to_netcdf(tmp, engine="h5netcdf"))
    arrays, meta = {}, {"attrs": attrs, "vars": {}, "coords": {}}
    for kind, items in (("vars", ds.data_vars), ("coords", ds.coords)):
        for name, da in items.items():
            key = f"{kind}__{name}"
            vals = da.values
            arrays[key] = vals.astype(str) if vals.dtype.kind in "OU" else vals
            meta[kind][name] = list(da.dims)

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, __meta__=np.asarray(json.dumps(meta)), **arrays)

    return _atomic(path, write)


def _atomic(path, write):
    """``write(tmp)`` to a hidden file beside ``path``, then rename it to ``path``: a killed
    run never leaves half a file (and globs for ``*.npz`` never see the temporary one)."""
    tmp = path.with_name("." + path.name + ".tmp")
    write(tmp)
    tmp.replace(path)
    return path


def _check_format(attrs, path):
    fmt = int(attrs.pop("gearjax_file_format", 1))  # files from before the field: format 1
    by = attrs.pop("gearjax_saved_by", "an earlier version")
    if fmt > FILE_FORMAT:
        raise ValueError(f"{str(path)!r} was written by gearjax {by} in file format {fmt}; this "
                         f"gearjax ({_version()}) reads formats up to {FILE_FORMAT}: upgrade "
                         "gearjax to read it")
    return attrs


def _plain(v):
    """An attribute read back from NetCDF as a plain Python value (numpy scalars are not
    JSON-serialisable and compare differently)."""
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def load(path):
    """Read a Dataset written by `gj.save` (``.npz`` or ``.nc``). A file that is not a
    gearjax result, or one written in a newer file format, is refused with a ValueError
    saying so."""
    import xarray as xr

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such file: {str(path)!r}")
    with open(path, "rb") as fh:
        magic = fh.read(8)
    if path.suffix == ".nc" and not magic.startswith(b"\x89HDF"):
        raise ValueError(f"{str(path)!r} is not a gearjax result file: a .nc result is "
                         f"NetCDF-4 (HDF5), and this file does not start with the HDF5 "
                         f"signature (its first bytes: {magic!r})")
    if magic.startswith(b"\x89HDF"):
        try:
            with xr.open_dataset(path, engine="h5netcdf", decode_times=False,
                                 decode_timedelta=False) as f:
                ds = f.load()
        except (OSError, ValueError) as exc:  # HDF5 but not NetCDF-4, or damaged
            raise ValueError(f"{str(path)!r} is not a gearjax result file (an HDF5 file "
                             f"h5netcdf cannot read: {exc})") from exc
        if "gearjax_file_format" not in ds.attrs:
            raise ValueError(f"{str(path)!r} is a NetCDF file but not a gearjax result (no "
                             "gearjax_file_format attribute); open it with xarray directly")
        ds.attrs = _check_format({k: _plain(v) for k, v in ds.attrs.items()}, path)
        return ds
    try:
        z = np.load(path, allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise ValueError(f"{str(path)!r} is not a gearjax result file (.npz or .nc): "
                         f"{exc}") from exc
    with z:
        if "__meta__" not in getattr(z, "files", ()):
            raise ValueError(f"{str(path)!r} is not a gearjax result file: no __meta__ entry "
                             "(written by gj.save?)")
        meta = json.loads(str(z["__meta__"]))
        attrs = _check_format(dict(meta["attrs"]), path)
        data = {n: (tuple(d), z[f"vars__{n}"]) for n, d in meta["vars"].items()}
        coords = {n: (tuple(d), z[f"coords__{n}"]) for n, d in meta["coords"].items()}
    return xr.Dataset(data, coords=coords, attrs=attrs)
