"""HDF5 files of runs: one file per run, readable with h5py alone.

Layout (format ``shrinkwarp.run``, version 1)::

    /                      attrs: format, format_version, complete, mode ("simulation" or
                           "percolation"), shrinkwarp_version, warp_version, created, device,
                           wall_time, params_json and every parameter as its own attribute
    /realisations/NNNNN/   attrs: index, lattice_seed, num_cells, num_beams, total_mass,
                           mean_beam_stiffness, substrate_stiffness, omega_max, dt, final_step,
                           start_step (0, or the loading step a static preload started from),
                           final_strain, final_damage, stop_reason, diverged_step (-1 if not);
                           a diverged realisation also diverged_cell and diverged_cause (the
                           test of the guard its state failed: shrinkwarp.run.divergence_cause)
        lattice/           cell_generator, cell_centroid, cell_area, cell_inertia,
                           cell_vertex_start, vertex_position, beam_cells, beam_rest_length,
                           beam_width, beam_angle, beam_edge (as in shrinkwarp.lattice.Lattice)
        breaks/            beam, step, time, strain, value, mode: one row per broken beam in break
                           order (step, then criterion value descending, then beam index)
        snapshots/         damage (S,), step (S,), displacement (S, N, 2), rotation (S, N),
                           intact (S, N_B); a snapshot never reached has step -1
        final/             displacement (N, 2), rotation (N,), intact (N_B,)

A file is written under a temporary name and renamed when complete, so a crash never leaves a
file that looks finished; ``complete`` is set last as a second guard. A lean run file
(``shrinkwarp.lean``, root attribute ``lean``) has the same layout without snapshots/ and final/,
with lattice/ holding cell_area alone, breaks/ without time and value (beam as int32, strain as
float32), and a fingerprint of each cell graph among its realisation's attributes.
"""

from __future__ import annotations

import datetime as _dt
import glob
import json
import os
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "RealisationResult",
    "write_run",
    "RunFileError",
    "attr_text",
    "open_checked",
    "open_run",
]

FORMAT = "shrinkwarp.run"
FORMAT_VERSION = 1
LATTICE_FIELDS = (
    "cell_generator",
    "cell_centroid",
    "cell_area",
    "cell_inertia",
    "cell_vertex_start",
    "vertex_position",
    "beam_cells",
    "beam_rest_length",
    "beam_width",
    "beam_angle",
    "beam_edge",
)


class RunFileError(ValueError):
    """A file is not a complete shrinkwarp run file."""


@dataclass
class RealisationResult:
    """Everything a run produced for one realisation (host arrays, float64 where real)."""

    attrs: dict
    lattice: object
    breaks: dict
    snapshots: dict
    final: dict


def no_snapshots(num_cells: int, num_beams: int) -> dict:
    """The ``snapshots`` of a run that took none (percolation, quasi-static): empty arrays of the right shapes."""
    return {
        "damage": np.zeros(0),
        "step": np.zeros(0, dtype=np.int64),
        "displacement": np.zeros((0, num_cells, 2)),
        "rotation": np.zeros((0, num_cells)),
        "intact": np.zeros((0, num_beams), dtype=bool),
    }


def _attr_value(value):
    if value is None:
        return "auto"
    if isinstance(value, (tuple, list)):
        return np.asarray(value, dtype=float)
    return value


def _writer_tag() -> str:
    import socket

    return f"{socket.gethostname()}-{os.getpid()}"


def temporary_path(path: Path) -> Path:
    """``PATH.HOST-PID.tmp``: this process's temporary file for ``path``, so that two writers of
    one output (overlapping sweeps, validation studies sharing a case) never write, or remove,
    each other's; the temporary files of dead processes of this host are removed on the way."""
    import socket

    path = Path(path)
    host = socket.gethostname()
    for old in path.parent.glob(glob.escape(path.name) + ".*.tmp"):
        tag = old.name[len(path.name) + 1 : -len(".tmp")]
        who, _, pid = tag.rpartition("-")
        if who != host or not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:  # its writer is gone: a crash's leftover
            old.unlink(missing_ok=True)
        except PermissionError:  # alive, another user's
            pass
    return path.with_name(f"{path.name}.{_writer_tag()}.tmp")


def _durable_replace(tmp: Path, path: Path) -> None:
    """Rename ``tmp`` to ``path`` after its data reached the disk, then make the rename durable:
    after a crash of the machine (not only of the process) the name holds the whole file or the
    previous one, never an empty one, which some file systems allow without these syncs."""
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    try:
        fd = os.open(path.parent, os.O_RDONLY)
    except OSError:  # a directory that cannot be opened (some platforms): the rename stands
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def append_line(path, line: str) -> None:
    """Append one line to a log that several processes may append to at once (validation studies
    sharing an output folder): the line goes in one ``write`` to a file opened for appending, under
    an exclusive lock where the platform has one, and reaches the disk before the call returns, so
    that two writers' lines never interleave and a crash loses at most the line being written. A
    log whose last line a killed writer left unfinished gets a line break first: the cut line stays
    one bad line, and this one is whole."""
    data = (line.rstrip("\n") + "\n").encode()
    fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        try:
            import fcntl
        except ImportError:  # Windows: O_APPEND alone
            fcntl = None
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)
            except OSError:  # a file system without locks: O_APPEND alone
                pass
        size = os.fstat(fd).st_size
        if size and hasattr(os, "pread") and os.pread(fd, 1, size - 1) != b"\n":
            data = b"\n" + data
        view = memoryview(data)
        while view:  # a regular file takes the whole line at once; loop for the exotic rest
            view = view[os.write(fd, view):]
        os.fsync(fd)
    finally:
        os.close(fd)  # releases the lock


@contextmanager
def atomic_file(path):
    """Yield this process's temporary path for ``path`` (``temporary_path``); when the block
    ends, rename it to ``path`` once on disk (``_durable_replace``); on an error, remove it. The
    block must have closed what it wrote there."""
    path = Path(path)
    tmp = temporary_path(path)
    try:
        yield tmp
        _durable_replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path, text: str) -> None:
    """Write a text file under a temporary name and rename it when written (``atomic_file``)."""
    with atomic_file(path) as tmp:
        tmp.write_text(text)


@contextmanager
def atomic_h5(path, fmt: str, version: int):
    """An HDF5 file written under a temporary name (``temporary_path``) and renamed to ``path``
    only when complete.

    The file gets ``format``, ``format_version`` and ``created`` attributes and ``complete``,
    which is False until the block has finished. An error removes the temporary file; a killed
    process leaves at most the temporary file, never one under the final name.
    """
    import h5py

    with atomic_file(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = fmt
        f.attrs["format_version"] = version
        f.attrs["complete"] = False
        f.attrs["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        yield f
        f.attrs["complete"] = True


def write_run(path, *, params: dict, attrs: dict, realisations: list[RealisationResult]) -> Path:
    """Write a run file atomically (temporary name, then rename)."""
    path = Path(path)
    with atomic_h5(path, FORMAT, FORMAT_VERSION) as f:
        f.attrs["params_json"] = json.dumps(params, sort_keys=True)
        for key, value in params.items():
            f.attrs[key] = _attr_value(value)
        for key, value in attrs.items():
            f.attrs[key] = _attr_value(value)
        group = f.create_group("realisations")
        for result in realisations:
            g = group.create_group(f"{result.attrs['index']:05d}")
            for key, value in result.attrs.items():
                g.attrs[key] = value
            lat = g.create_group("lattice")
            for name in LATTICE_FIELDS:
                lat.create_dataset(name, data=np.asarray(getattr(result.lattice, name)), compression="gzip")
            for sub, data in (("breaks", result.breaks), ("snapshots", result.snapshots), ("final", result.final)):
                h = g.create_group(sub)
                for name, values in data.items():
                    values = np.asarray(values)
                    h.create_dataset(name, data=values, compression="gzip" if values.size > 64 else None)
    return path


def attr_text(value) -> str:
    """An HDF5 string attribute as ``str`` (h5py gives ``bytes`` for fixed-length strings)."""
    return value.decode() if isinstance(value, bytes) else str(value)


def open_checked(path, fmt: str, what: str):
    """Open an HDF5 file of format ``fmt`` for reading, after checking that it is complete.

    Returns an open ``h5py.File``; raises RunFileError with a one-line reason otherwise
    (``what`` names the kind of file in the message, e.g. "run").
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise RunFileError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise RunFileError(f"{path}: not an HDF5 file (or truncated)") from None
    if f.attrs.get("format") != fmt:
        f.close()
        raise RunFileError(f"{path}: not a shrinkwarp {what} file")
    if not bool(f.attrs.get("complete", False)):
        f.close()
        raise RunFileError(f"{path}: the {'run' if what == 'run' else 'analysis'} did not finish writing this file")
    return f


def open_run(path):
    """Open a run file for reading after checking that it is a complete shrinkwarp run."""
    return open_checked(path, FORMAT, "run")
