"""Atomic file output: a result file is either complete or absent, never half-written."""

from __future__ import annotations

import errno
import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path

#: Characters a file stem made of a user's name may not hold: separators, the characters other
#: systems refuse in file names, control characters.
_BAD_STEM = re.compile(r'[\x00-\x1f\x7f/\\<>:"|?*]')
#: Longest stem [bytes of UTF-8]: the temporary files beside it add about 20 to a 255 limit.
STEM_MAX_BYTES = 120


#: Stems an output folder keeps for itself: a run's stem ``report`` had removed the report.md of
#: the runs beside it as a stale file of its own (and ``reproduce`` then its report.nc).
RESERVED_STEMS = ("report", "manifest")


def check_stem(name, key: str, reserved: tuple[str, ...] = ()) -> str:
    """``name`` if it can name files inside an output folder (never outside it, never hidden,
    none of ``reserved``, any case): otherwise a :class:`~l1hsv.errors.ParameterError` naming
    ``key``."""
    from l1hsv.errors import ParameterError

    if isinstance(name, str) and name.lower() in reserved:
        raise ParameterError(key, f"{name!r} names the output folder's own files "
                                  f"({', '.join(f'{r}.*' for r in reserved)}); choose another")

    if (not isinstance(name, str) or not name or name != name.strip() or name.startswith(".")
            or len(name.encode("utf-8", "replace")) > STEM_MAX_BYTES or _BAD_STEM.search(name)):
        raise ParameterError(key, f"names the output files, so it must be 1-{STEM_MAX_BYTES} "
                                  f"bytes without / \\ < > : \" | ? * or control characters, "
                                  f"not start with '.' nor start or end with a space; got "
                                  f"{name!r}")
    return name


def usable_path(path, key: str) -> Path:
    """``path`` as a :class:`~pathlib.Path` the system can look at, or a
    :class:`~l1hsv.errors.ParameterError` naming ``key`` with the system's reason (a name too
    long for it made ``Path.exists()`` raise: a traceback and exit 1, the code of a diverged
    run)."""
    from l1hsv.errors import ParameterError

    p = Path(path)
    try:
        p.exists()
    except OSError as exc:
        shown = str(p) if len(str(p)) <= 80 else str(p)[:60] + "..." + str(p)[-15:]
        raise ParameterError(key, f"cannot use {shown!r}: {exc.strerror or exc}") from None
    return p


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, write: Callable[[str], object]) -> Path:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, then rename it to ``path``
    (with the usual permissions, 0666 less the umask). On any error the temporary file is
    removed and ``path`` is left as it was."""
    from l1hsv._signals import held

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with held():    # an interrupt waits for the file (or its removal): never a half or a temp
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


def unwritable(path: str | Path, exc: OSError | None = None) -> str:
    """Why a file cannot be written at ``path``, in words that name the user's path (a folder
    of that name, a file where a folder should be, the system's reason), not the temporary
    file beside it."""
    path = Path(path)
    if path.is_dir():
        return f"{str(path)!r} is a folder, not a file"
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                return f"{str(path)!r} is under {str(parent)!r}, a file, not a folder"
            break
    reason = (exc.strerror or str(exc)) if exc is not None else "cannot be written"
    return f"cannot write {str(path)!r}: {reason}"


def write_file(write: Callable[[Path], object], path: str | Path, key: str = "path"):
    """``write(path)`` for a file the user named, its failures as a
    :class:`~l1hsv.errors.ParameterError` naming ``key`` (a raw IsADirectoryError named the
    temporary file beside the path)."""
    from l1hsv.errors import ParameterError

    if isinstance(path, bytes) or not isinstance(path, str | os.PathLike) or \
            not isinstance(os.fspath(path), str) or not os.fspath(path):
        # 3 and b"x.nc" had raised a TypeError from pathlib; "" had read "'.' is a folder"
        raise ParameterError(key, f"must be a file's path (a str or path), got {path!r:.60}")
    path = usable_path(path, key)
    if path.is_dir():
        raise ParameterError(key, unwritable(path))
    if path.is_symlink() or (path.exists() and not path.is_file()):
        # the atomic rename replaces what the name holds: a link (not its target), or a device
        # (/dev/full had been replaced by a regular file, and the write reported a success)
        what = "a symbolic link" if path.is_symlink() else "not a regular file (a device, a pipe)"
        raise ParameterError(key, f"{str(path)!r} is {what}: a result is written as a new "
                                  f"file in its place, so give the path of a regular file")
    try:
        return write(path)
    except OSError as exc:
        raise ParameterError(key, unwritable(path, exc)) from None


def atomic_write_file(path: str | Path, write: Callable[[str], object], key: str = "path"):
    """:func:`atomic_write` of a file the user named: ``write(tmp_path)``, then the rename, its
    failures (a folder of that name, a full disk) a :class:`~l1hsv.errors.ParameterError`
    naming ``key`` (:func:`write_file`)."""
    return write_file(lambda p: atomic_write(p, write), path, key)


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


def _storable(attrs) -> dict:
    """Attributes netCDF can hold: booleans as 0/1, None as ""."""
    return {k: (int(v) if isinstance(v, bool) else "" if v is None else v)
            for k, v in attrs.items()}


def write_netcdf(data, path: str | Path) -> Path:
    """``data`` as netCDF4, every variable and attribute (booleans and None made storable):
    an ``xarray.Dataset`` through xarray, or a :class:`~l1hsv.sim.simulate.SimResult` straight
    from its log and provenance with netCDF4 (no dataset built, xarray and pandas not imported:
    0.2-0.5 s of a ``simulate --no-figures`` process). Both files open
    (``xarray.open_dataset``) to the same dataset: the result's (tested)."""
    log = getattr(data, "log", None)
    if log is None:
        clean = data.copy()
        clean.attrs = _storable(data.attrs)
        return atomic_write(path, lambda p: _netcdf_failure_as_oserror(
            clean.to_netcdf, p, engine="netcdf4", format="NETCDF4"))
    attrs = _storable({**log.attrs, **(data.provenance() if data.provenance else {})})
    return atomic_write(path, lambda p: _netcdf_failure_as_oserror(_write_log, p, log, attrs))


def _netcdf_failure_as_oserror(write, *args, **kwargs):
    """``write(*args, **kwargs)``, the netCDF library's failure to write (a full disk gave
    ``RuntimeError: NetCDF: HDF error``) raised as the OSError it is, so that the caller names
    the file (the data were checked before)."""
    try:
        return write(*args, **kwargs)
    except RuntimeError as exc:
        raise OSError(errno.EIO, f"the netCDF library could not write it ({exc}; a full "
                                 f"disk?)") from None


def _write_log(path: str, log, attrs: dict) -> None:
    """The log's series along ``time`` as float64 netCDF4 variables, NaN their fill value (as
    xarray writes them)."""
    import netCDF4
    import numpy as np

    with netCDF4.Dataset(path, "w", format="NETCDF4") as nc:
        nc.createDimension("time", log.time.size)
        series = {"time": (log.time, {"units": "s", "long_name": "time"}), **log.variables}
        for name, (values, var_attrs) in series.items():
            v = nc.createVariable(name, "f8", ("time",), fill_value=np.nan)
            v.setncatts(_storable(var_attrs))
            v[:] = np.ascontiguousarray(values, dtype=float)
        nc.setncatts(attrs)


def write_csv(data, path: str | Path) -> Path:
    """The variables of ``data`` (an ``xarray.Dataset`` or a
    :class:`~l1hsv.sim.simulate.SimResult`, read from its log) along ``time`` as CSV, one
    column each named ``<name>_<unit>`` (e.g. ``gamma_rad``, ``V_m_s``, ``M_a_N_m``), first
    column ``time_s``; ten digits."""
    import numpy as np

    log = getattr(data, "log", None)
    if log is None:
        cols = {n: (data[n].values, data[n].attrs) for n in data.data_vars
                if data[n].dims == ("time",)}
        t = data["time"].values
    else:
        cols, t = log.variables, log.time
    header = ",".join(["time_s", *(f"{n}_{_unit_suffix(a.get('units', ''))}"
                                   for n, (_, a) in cols.items())])
    table = np.column_stack([np.asarray(t, dtype=float),
                             *(np.asarray(v, dtype=float) for v, _ in cols.values())])
    # numpy's writer: about ten times faster than pandas' formatter
    return atomic_write(path, lambda p: np.savetxt(p, table, fmt="%.10g", delimiter=",",
                                                   header=header, comments=""))


#: The file in an output folder that names every file of the run that wrote it.
MANIFEST = "manifest.json"


def _stem(name: str) -> str:
    """A result file's stem: its name without its suffix (``gamma-step.nc`` -> ``gamma-step``,
    ``gamma-2.5deg.nc`` -> ``gamma-2.5deg``: a run writes one suffix to each of its stems'
    files; cut at the first dot, a scenario ``gamma-2`` had replaced, and so removed, the
    files of ``gamma-2.5deg``)."""
    return name.rsplit(".", 1)[0]


class RunFolder:
    """An output folder that is always consistent: a run's files are written to a staging
    folder beside them (unique per process) and moved into place together at :meth:`commit`,
    which writes :data:`MANIFEST` last (each file's size, SHA-256 and command; the latest
    command and the time). A run replaces the results of its own stems: files of an earlier
    run with one of this run's stems that it does not rewrite (a ``.csv`` written before, not
    now) are removed; the results of other stems are kept, with their manifest entries (the
    speed step's files stay beside the flight-path step's). A file of this run's names that
    the earlier manifest does not list (the user's, a campaign's report) is never replaced:
    the run is refused. Nothing is created before the first
    file; a run that fails or is interrupted, or whose files cannot all be moved into place,
    leaves the folder as it was (and no folder at all if it did not exist). ``field`` names
    the folder in errors (the CLI's ``--out``)."""

    def __init__(self, path, command: str, field: str = "out_dir"):
        self.path = Path(path)
        self.command = command
        self.field = field
        self._stage: Path | None = None
        self._created: list[Path] = []

    @property
    def stage(self) -> Path:
        """The staging folder (created on first use)."""
        return self.open()

    def open(self) -> Path:
        """Create the staging folder (and the output folder) if not yet there; returns it."""
        if self._stage is None:
            missing = []
            p = self.path
            while not p.exists():
                missing.append(p)
                p = p.parent
            from l1hsv._signals import held, on_abort

            # held: an interrupt between the folder's creation and its registration for
            # clean-up would leave it behind (seen once in 16 SIGINTs 0.6 s into a run)
            with held():
                self.path.mkdir(parents=True, exist_ok=True)
                self._created = missing
                self._stage = Path(tempfile.mkdtemp(prefix=".l1hsv-run-", dir=self.path))
                on_abort(self.abandon)
        return self._stage

    def final(self, staged: Path) -> Path:
        """Where a staged file will be once committed."""
        return self.path / Path(staged).name

    def preflight(self, names, old: dict | None = None) -> None:
        """Refuse, before anything is flown or written, what :meth:`commit` would refuse for
        files ``names``: a folder of one's name, or a file the earlier manifest does not list
        (the user's, or another tool's: a campaign's report.md), never replaced (a whole run
        had been flown, its results printed, before the refusal)."""
        old = self._previous() if old is None else old
        for name in names:
            target = self.path / name
            if target.exists() and not target.is_file():
                self._refuse(f"{str(target)!r} is not a file (a folder?): this run's "
                             f"{name} cannot replace it; nothing was written")
            if target.exists() and name not in old:
                # not written by an earlier run here (its manifest does not list it): the
                # user's, or another tool's (a campaign's report.md), never overwritten
                self._refuse(f"{str(target)!r} is not a file of an earlier l1hsv run in "
                             f"this folder (its {MANIFEST} does not list it): not "
                             f"replaced; nothing was written (another folder, or remove "
                             f"it)")

    def commit(self) -> list[Path]:
        """Move the staged files into place, remove the earlier files of the same stems that
        this run does not rewrite, write the manifest; returns the final paths. All or
        nothing: a target that is not a regular file (a folder of that name) is refused
        before anything moves, and a move that fails puts every file back
        (:class:`~l1hsv.errors.ParameterError` naming :attr:`field`)."""
        import hashlib
        import json
        import time

        from l1hsv import __version__
        from l1hsv._signals import held

        with held():
            staged = sorted(p for p in self.stage.iterdir() if p.is_file())
            files = {}
            for p in staged:
                files[p.name] = {"bytes": p.stat().st_size,
                                 "sha256": hashlib.sha256(p.read_bytes()).hexdigest(),
                                 "command": self.command}
            old = self._previous()
            self.preflight(files, old)
            target = self.path / MANIFEST
            if target.exists() and not target.is_file():
                self._refuse(f"{str(target)!r} is not a file (a folder?): this run's "
                             f"{MANIFEST} cannot replace it; nothing was written")
            stems = {_stem(n) for n in files}
            stale = [n for n in old if _stem(n) in stems and n not in files]
            kept = {n: e for n, e in old.items() if _stem(n) not in stems
                    and (self.path / n).is_file()}
            manifest = {"command": self.command, "l1hsv_version": __version__,
                        "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                        "files": dict(sorted({**kept, **files}.items()))}
            # staged like the run's files and moved in with them: a manifest that cannot be
            # written (a full disk) fails before anything moves (it had been written after the
            # files were in place, and a failure there left them without it)
            staged_manifest = self.stage / MANIFEST
            try:
                staged_manifest.write_text(json.dumps(manifest, indent=1))
            except OSError as exc:
                self._refuse(f"cannot write the run's {MANIFEST} ({exc.strerror or exc}): "
                             f"the folder is as it was")
            os.chmod(staged_manifest, 0o666 & ~_umask())
            self._swap([*staged, staged_manifest], stale)
            self._remove_stage()
        return [self.path / name for name in files]

    def _swap(self, staged: list[Path], stale: list[str]) -> None:
        """Move the earlier files this run replaces or removes aside (into the staging
        folder), then the staged ones into place; on an error, undo every move and raise."""
        aside = self.stage / ".replaced"
        aside.mkdir()
        moved_aside, moved_in = [], []
        try:
            for name in [p.name for p in staged] + stale:
                if (self.path / name).is_file():
                    os.replace(self.path / name, aside / name)
                    moved_aside.append(name)
            for p in staged:
                os.replace(p, self.path / p.name)
                moved_in.append(p)
        except OSError as exc:
            for p in reversed(moved_in):
                try:
                    os.replace(self.path / p.name, p)
                except OSError:
                    pass
            for name in reversed(moved_aside):
                try:
                    os.replace(aside / name, self.path / name)
                except OSError:
                    pass
            self._refuse(f"cannot move the run's files into {str(self.path)!r} "
                         f"({exc.strerror or exc}): the folder is as it was")

    def _refuse(self, message: str):
        from l1hsv.errors import ParameterError

        raise ParameterError(self.field, message)

    def _previous(self) -> dict[str, dict]:
        """The earlier manifest's files (name -> entry), or none."""
        import json

        try:
            data = json.loads((self.path / MANIFEST).read_text())
            names = data.get("files", {})
            return {n: (e if isinstance(e, dict) else {}) for n, e in names.items()
                    if isinstance(n, str) and n and "/" not in n and n != MANIFEST
                    and not n.startswith(".")}
        except (OSError, ValueError, AttributeError):
            return {}

    def _remove_stage(self):
        import shutil

        from l1hsv._signals import forget

        if self._stage is not None:
            shutil.rmtree(self._stage, ignore_errors=True)
            self._stage = None
        forget(self.abandon)

    def abandon(self):
        """Remove the staging folder (and the output folders this run created, if empty)."""
        self._remove_stage()
        for p in self._created:
            try:
                p.rmdir()
            except OSError:
                break

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is not None:
            from l1hsv._signals import held

            with held():
                self.abandon()
        return False


#: The largest input file (TOML, CSV) read [bytes]: far above any scenario, design or parameter
#: file (the shipped ones are below 20 kB) and far below what a mistaken path could name.
MAX_INPUT_BYTES = 16 * 1024 * 1024


def read_text_file(path, what: str, field: str = "path", error=None) -> str:
    """The text of the user's file ``path`` (UTF-8, a leading byte-order mark dropped), or a
    one-line typed error (``error``, default :class:`~l1hsv.errors.ParameterError`, with
    ``field``) that says what is wrong: missing, a directory, not a regular file, too large,
    not text (NUL bytes, not UTF-8)."""
    from l1hsv.errors import ParameterError

    error = error or ParameterError
    if isinstance(path, str) and not path.strip():     # Path("") is the current folder
        raise error(field, f"must name the {what}, got {path!r}")
    p = Path(path)
    name = f"{what} {str(path)!r}"
    try:
        if p.is_dir():
            raise error(field, f"{name} is a folder, not a file")
        size = p.stat().st_size
    except FileNotFoundError:
        raise error(field, f"no {what} at {str(path)!r}") from None
    except OSError as exc:
        raise error(field, f"cannot read {name}: {exc.strerror}") from None
    if not p.is_file():
        raise error(field, f"{name} is not a regular file")
    if size > MAX_INPUT_BYTES:
        raise error(field, f"{name} has {size} bytes; an input file may have at most "
                           f"{MAX_INPUT_BYTES}")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise error(field, f"cannot read {name}: {exc.strerror}") from None
    if b"\x00" in data:
        raise error(field, f"{name} is not a text file (it holds NUL bytes)")
    try:
        return data.decode("utf-8-sig")       # a byte-order mark (an Excel export) dropped
    except UnicodeDecodeError as exc:
        raise error(field, f"{name} is not UTF-8 text (byte {exc.start})") from None


def read_toml_file(path, what: str, field: str = "path", error=None) -> dict:
    """A user's TOML file (:func:`read_text_file`), parsed; invalid TOML is a typed error."""
    import tomllib

    from l1hsv.errors import ParameterError

    error = error or ParameterError
    text = read_text_file(path, what, field, error)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(field, f"{what} {str(path)!r} is not valid TOML: {exc}") from None
