"""Atomic file output: a result file is either complete or absent, never half-written."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, write: Callable[[str], object]) -> Path:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, then rename it to ``path``
    (with the usual permissions, 0666 less the umask). On any error the temporary file is
    removed and ``path`` is left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def remove_partial(path: str | Path) -> None:
    """Remove the temporary files :func:`atomic_write` leaves beside ``path`` when its writer is
    killed mid-write (e.g. a dead worker process); ``path`` itself is untouched."""
    path = Path(path)
    for tmp in path.parent.glob(f".{path.name}.*{path.suffix}"):
        tmp.unlink(missing_ok=True)


def _unit_suffix(units: str) -> str:
    units = (units or "").strip()
    if units in ("", "1"):
        return "1"
    return units.replace("/", "_").replace(" ", "_").replace("^", "")


def write_netcdf(ds, path: str | Path) -> Path:
    """``ds`` as netCDF4 (every variable and attribute; booleans and None made storable)."""
    clean = ds.copy()
    clean.attrs = {k: (int(v) if isinstance(v, bool) else "" if v is None else v)
                   for k, v in ds.attrs.items()}
    return atomic_write(path, lambda p: clean.to_netcdf(p, engine="netcdf4", format="NETCDF4"))


def write_csv(ds, path: str | Path) -> Path:
    """The variables of ``ds`` along ``time`` as CSV, one column each named ``<name>_<unit>``
    (e.g. ``gamma_rad``, ``V_m_s``, ``M_a_N_m``), first column ``time_s``; ten digits."""
    import numpy as np

    names = [n for n in ds.data_vars if ds[n].dims == ("time",)]
    header = ",".join(["time_s", *(f"{n}_{_unit_suffix(ds[n].attrs.get('units', ''))}"
                                   for n in names)])
    table = np.column_stack([np.asarray(ds["time"].values, dtype=float),
                             *(np.asarray(ds[n].values, dtype=float) for n in names)])
    # numpy's writer: about ten times faster than pandas' formatter
    return atomic_write(path, lambda p: np.savetxt(p, table, fmt="%.10g", delimiter=",",
                                                   header=header, comments=""))
