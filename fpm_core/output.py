"""Simulation results: an append-only VTKHDF file plus optional VTU frames.

Layout of ``<out_dir>/``::

    results.vtkhdf          HDF5, opened directly by ParaView >= 5.12 (vtkHDFReader)
      /VTKHDF               VTKHDF 2.2 transient PolyData, one frame per step:
        Points (P, 3)           all frames' positions concatenated (2D padded with z = 0)
        NumberOfPoints (F,)
        Vertices/               one vertex cell per particle; Lines/, Polygons/, Strips/ are
                                empty but present (VTK requires all four)
        PointData/velocity (P, 3), PointData/<field> (P,)
        Steps/                  Values (F,) times, attribute NSteps, per-frame offsets
      /fpmflow              ours, ignored by VTK:
        spec                    case spec, JSON string
        step (F,)               solver step number of each frame
        diagnostics/<name> (F,) one float per frame
        attributes: dim, fields (JSON list), format_version, metadata (JSON object)
    results.pvd             ParaView collection of frames/k.vtu (when vtu=True)
    frames/k.vtu            one VTU per frame, written with meshio

Crash safety: each frame is written in three phases, each ending with ``flush()``: (1) all
data except the time (datasets grow past the committed frames, which readers ignore), (2) the
commit record ``Steps/NSteps``, a single in-place attribute write, (3) the time,
``Steps/Values``. VTK 9.7 copies the whole of ``Steps/Values`` into a buffer of NSteps entries,
so Values must never be longer than NSteps; the order keeps ``len(Values) <= NSteps``. A frame
is complete once both cover it; a process killed at any point leaves every earlier frame
readable. (Killed between phases 2 and 3, VTK shows the last frame with time 0.) The file uses
the HDF5 1.8 format (``libver="v108"``): superblock v3 (libver >= v110, and SWMR) keeps an
"open for writing" flag on disk after a crash that makes every non-SWMR reader, VTK included,
refuse the file. Flushing hands data to the OS, which survives a killed process (not a power
cut: there is no fsync).

Full disks: HDF5 cannot close a file whose last flush met ENOSPC, and the handle then crashes the
process (SIGSEGV) when it is freed or at exit. So a writer keeps ``.headroom``, a file of allocated
bytes beside the results, sized for one frame's data and chunks, and deletes it before closing:
the close then has room even on a disk that a write (or another process) has filled.

Resuming (``ResultWriter(..., keep_frames=k)``): the file is reopened and cut back to its first
k frames, the commit record first, so frames past a checkpoint are dropped, never duplicated.
"""

from __future__ import annotations

import errno
import json
import math
import operator
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from fpm_core.spec import FIELD_NAMES

RESULTS_NAME = "results.vtkhdf"
PVD_NAME = "results.pvd"
FRAMES_DIR = "frames"
HEADROOM_NAME = ".headroom"
FORMAT_VERSION = 1
VTKHDF_VERSION = (2, 2)
TOPOLOGIES = ("Vertices", "Lines", "Polygons", "Strips")
INTEGER_FIELDS = frozenset({"kind", "free_surface"})

# v108 = HDF5 1.8 format: checksummed metadata, and no superblock flag left behind by a crash.
_LIBVER = ("v108", "v108")
_PARTICLE_CHUNK = 16384  # rows per chunk of per-particle datasets (384 KiB for vectors)
_FRAME_CHUNK = 256  # rows per chunk of per-frame datasets
_HEADROOM_MARGIN = 1 << 20  # bytes beyond one frame's data and chunks, for the metadata written at close


class ResultWriter:
    """Append frames of a particle simulation to ``out_dir`` (see the module docstring).

    Every frame is flushed before ``write_frame`` returns, so frames written stay valid even
    if ``close()`` is never called. ``close()`` records final metadata; used as a context
    manager, an exception leaving the block is recorded as ``status: "error"``.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        *,
        spec_json: str,
        dim: int,
        fields: Sequence[str],
        vtu: bool = True,
        metadata: Mapping[str, Any] | None = None,
        keep_frames: int | None = None,
    ) -> None:
        """A new results file in ``out_dir``, or with ``keep_frames``, the existing one cut back to
        its first ``keep_frames`` frames (the frames past a checkpoint), to be appended to."""
        self._dim = _checked_dim(dim)
        self._fields = _checked_fields(fields)
        _checked_json_object(spec_json)
        self._metadata = {
            "status": "running",
            "version": _package_version(),
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            **(metadata or {}),
        }
        metadata_json = _to_json(self._metadata)
        self._dir = Path(out_dir)
        self._dir.mkdir(parents=True, exist_ok=True)
        self._vtu = vtu
        self._pvd_entries: list[tuple[float, str]] = []
        self._n_frames = 0
        self._n_points = 0
        self._last_time = -math.inf
        self._diagnostic_names: tuple[str, ...] | None = None
        self._failure: BaseException | None = None
        self._appendables: dict[str, _Appendable] = {}
        self._headroom = self._dir / HEADROOM_NAME
        allocate(self._headroom, _HEADROOM_MARGIN)
        if keep_frames is not None:
            self._reopen(keep_frames, spec_json)
            return
        if vtu:
            _prepare_frames_dir(self._dir / FRAMES_DIR, keep=0)
            _write_pvd(self._dir / PVD_NAME, self._pvd_entries)
        # No HDF5 file lock, so that readers (Result, ParaView) can follow a running job, in
        # this process or another. One output directory takes one writer at a time.
        self._file = h5py.File(self._dir / RESULTS_NAME, "w", libver=_LIBVER, locking=False)
        _create_layout(self._file, self._fields, self._dim, spec_json, metadata_json)
        self._file.flush()

    def _reopen(self, keep: int, spec_json: str) -> None:
        """Open the existing file, drop every frame from ``keep`` on (and their VTU files), take the new spec."""
        f = self._file = h5py.File(self._dir / RESULTS_NAME, "r+", libver=_LIBVER, locking=False)
        committed = _committed_frames(f)
        if committed < keep:
            f.close()
            raise ValueError(f"{self.path} holds {committed} complete frames, fewer than the {keep} of the checkpoint")
        stored = tuple(json.loads(f["fpmflow"].attrs["fields"]))
        if stored != self._fields or int(f["fpmflow"].attrs["dim"]) != self._dim:
            f.close()
            raise ValueError(f"{self.path} stores fields {list(stored)}, not {list(self._fields)}")
        points = int(f["VTKHDF/NumberOfPoints"][:keep].sum())
        # the commit record first: a crash while cutting back leaves a file with `keep` frames
        f["VTKHDF/Steps"].attrs.modify("NSteps", np.int64(keep))
        f.flush()
        f.visititems(lambda path, node: _cut_back(path, node, keep, points))
        del f["fpmflow/spec"]
        f["fpmflow"].create_dataset("spec", data=spec_json, dtype=h5py.string_dtype())
        earlier = json.loads(f["fpmflow"].attrs["metadata"])
        self._metadata = {**earlier, **self._metadata, "created": earlier.get("created", self._metadata["created"])}
        f["fpmflow"].attrs["metadata"] = _to_json(self._metadata)
        f.flush()
        self._n_frames, self._n_points = keep, points
        times = f["VTKHDF/Steps/Values"][:keep]
        self._last_time = float(times[-1]) if keep else -math.inf
        names = tuple(f["fpmflow/diagnostics"])
        self._diagnostic_names = names if keep else None
        if self._vtu:
            _prepare_frames_dir(self._dir / FRAMES_DIR, keep=keep)
            self._pvd_entries = [(float(t), f"{FRAMES_DIR}/{k}.vtu") for k, t in enumerate(times)]
            _write_pvd(self._dir / PVD_NAME, self._pvd_entries)

    def sync(self) -> None:
        """Make the frames written so far durable (fsync), as a checkpoint that counts them is about to be."""
        self._file.flush()
        os.fsync(self._file.id.get_vfd_handle())

    @property
    def n_frames(self) -> int:
        return self._n_frames

    @property
    def path(self) -> Path:
        """The ``results.vtkhdf`` file."""
        return self._dir / RESULTS_NAME

    def write_frame(
        self,
        step: int,
        t: float,
        data: Mapping[str, np.ndarray],
        diagnostics: Mapping[str, float],
    ) -> None:
        """Append one frame; ``data`` holds position, velocity and exactly the writer's fields."""
        if not self._file:
            raise RuntimeError("write_frame() after close()")
        if self._failure is not None:
            raise RuntimeError("an earlier write_frame() failed; this writer is unusable") from self._failure
        step = _checked_step(step)
        t = self._checked_time(t)
        arrays = _validated_arrays(data, self._dim, self._fields)
        diag = self._validated_diagnostics(diagnostics)
        try:
            self._append(step, t, arrays, diag)
        except BaseException as err:
            self._failure = err  # the file is fine, but our counters may no longer match it
            raise

    def _append(self, step: int, t: float, arrays: Mapping[str, np.ndarray], diag: Mapping[str, float]) -> None:
        """The three phases described in the module docstring."""
        frame = self._n_frames
        if frame == 0:
            self._create_diagnostics(tuple(diag))
        rows = self._frame_rows(step, arrays, diag)
        if frame == 0:
            self._size_headroom(rows)
        for path, start, values in rows:
            self._appendable(path).put(start, values)
        self._file.flush()
        self._file["VTKHDF/Steps"].attrs.modify("NSteps", np.int64(frame + 1))
        self._file.flush()
        self._appendable("VTKHDF/Steps/Values").put(frame, [t])
        self._file.flush()

        self._n_frames += 1
        self._n_points += len(arrays["position"])
        self._last_time = t
        if self._vtu:
            self._write_vtu_frame(frame, t, arrays)

    def _size_headroom(self, rows: list[tuple[str, int, Any]]) -> None:
        """Room to flush a failed frame's data and its new chunks at close (frames keep their size)."""
        data = sum(np.asarray(values).nbytes for _, _, values in rows)
        chunks = sum(self._appendable(path).chunk_bytes for path, _, _ in rows)
        allocate(self._headroom, _HEADROOM_MARGIN + data + chunks)

    def _appendable(self, path: str) -> _Appendable:
        if path not in self._appendables:
            self._appendables[path] = _Appendable(self._file[path])
        return self._appendables[path]

    def close(self, metadata: Mapping[str, Any] | None = None) -> None:
        """Merge ``metadata`` into the run metadata (status defaults to "ok") and close."""
        if not self._file:
            return
        self._metadata = {**self._metadata, "status": "ok", **(metadata or {})}
        self._headroom.unlink(missing_ok=True)  # first: the close below may need the room
        self._file["fpmflow"].attrs["metadata"] = _to_json(self._metadata)
        self._file.close()

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close(None if exc is None else {"status": "error", "error": repr(exc)})

    def _checked_time(self, t: float) -> float:
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"frame time must be finite, got {t}")
        if t <= self._last_time:
            raise ValueError(f"frame times must increase: {t} after {self._last_time}")
        return t

    def _validated_diagnostics(self, diagnostics: Mapping[str, float]) -> dict[str, float]:
        if self._diagnostic_names is None:
            names = tuple(diagnostics)
            for name in names:
                _check_h5_name(name, "diagnostic")
        else:
            names = self._diagnostic_names
            if set(diagnostics) != set(names):
                missing = sorted(set(names) - set(diagnostics))
                extra = sorted(set(diagnostics) - set(names))
                raise ValueError(
                    f"diagnostics must have the first frame's names: missing {missing}, unexpected {extra}"
                )
        return {name: _real_scalar(diagnostics[name], f"diagnostic {name!r}") for name in names}

    def _create_diagnostics(self, names: tuple[str, ...]) -> None:
        group = self._file["fpmflow/diagnostics"]
        for name in names:
            _create_appendable(group, name, np.float64, chunk=_FRAME_CHUNK)
        self._diagnostic_names = names

    def _frame_rows(
        self, step: int, arrays: Mapping[str, np.ndarray], diag: Mapping[str, float]
    ) -> list[tuple[str, int, Any]]:
        """(dataset path, first row, rows) of every append of one frame but its time."""
        k, p0, n = self._n_frames, self._n_points, len(arrays["position"])
        ids = np.arange(n, dtype=np.int64)
        # Offsets holds NumberOfCells + 1 entries per frame, hence the extra k (one per part).
        rows: list[tuple[str, int, Any]] = [
            ("VTKHDF/NumberOfPoints", k, [n]),
            ("VTKHDF/Points", p0, arrays["position"]),
            ("VTKHDF/Vertices/NumberOfCells", k, [n]),
            ("VTKHDF/Vertices/NumberOfConnectivityIds", k, [n]),
            ("VTKHDF/Vertices/Offsets", p0 + k, np.arange(n + 1, dtype=np.int64)),
            ("VTKHDF/Vertices/Connectivity", p0, ids),
        ]
        for topology in TOPOLOGIES[1:]:
            rows += [
                (f"VTKHDF/{topology}/NumberOfCells", k, [0]),
                (f"VTKHDF/{topology}/NumberOfConnectivityIds", k, [0]),
                (f"VTKHDF/{topology}/Offsets", k, [0]),
            ]
        cell_offsets = [[p0, 0, 0, 0]]  # cells and connectivity ids so far, per topology
        rows += [
            ("VTKHDF/Steps/PartOffsets", k, [k]),
            ("VTKHDF/Steps/NumberOfParts", k, [1]),
            ("VTKHDF/Steps/PointOffsets", k, [p0]),
            ("VTKHDF/Steps/CellOffsets", k, cell_offsets),
            ("VTKHDF/Steps/ConnectivityIdOffsets", k, cell_offsets),
            ("fpmflow/step", k, [step]),
        ]
        for name in ("velocity", *self._fields):
            rows += [
                (f"VTKHDF/PointData/{name}", p0, arrays[name]),
                (f"VTKHDF/Steps/PointDataOffsets/{name}", k, [p0]),
            ]
        rows += [(f"fpmflow/diagnostics/{name}", k, [value]) for name, value in diag.items()]
        return rows

    def _write_vtu_frame(self, frame: int, t: float, arrays: Mapping[str, np.ndarray]) -> None:
        import meshio  # here: ~60 ms of every start, and only VTU frames need it

        relative = f"{FRAMES_DIR}/{frame}.vtu"
        points = arrays["position"]
        mesh = meshio.Mesh(
            points,
            [("vertex", np.arange(len(points)).reshape(-1, 1))],
            point_data={name: arrays[name] for name in ("velocity", *self._fields)},
        )
        target = self._dir / relative
        tmp = target.with_name(f".{target.name}.tmp")
        try:
            meshio.write(tmp, mesh, file_format="vtu")
            os.replace(tmp, target)
        except BaseException:
            tmp.unlink(missing_ok=True)  # e.g. a full disk: leave no torn file taking space
            raise
        self._pvd_entries.append((t, relative))
        _write_pvd(self._dir / PVD_NAME, self._pvd_entries)


class Result:
    """Read access to a results file, also while another process is still appending to it.

    Each access opens the file read-only and reads only complete frames.
    """

    def __init__(self, path: Path, *, dim: int, fields: tuple[str, ...], spec: dict[str, Any]) -> None:
        self.path = path
        self.dim = dim
        self.fields = fields
        self.spec = spec

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Result:
        """Open ``path``: an output directory or its ``results.vtkhdf`` file."""
        path = Path(path)
        if path.is_dir():
            path = path / RESULTS_NAME
        if not path.is_file():
            raise FileNotFoundError(f"no results file at {path}")
        with _open_read(path) as f:
            if "fpmflow" not in f or "VTKHDF" not in f:
                raise ValueError(f"{path} is not an fpmflow results file")
            group = f["fpmflow"]
            return cls(
                path,
                dim=int(group.attrs["dim"]),
                fields=tuple(json.loads(group.attrs["fields"])),
                spec=json.loads(group["spec"][()]),
            )

    @property
    def n_frames(self) -> int:
        with _open_read(self.path) as f:
            return _committed_frames(f)

    @property
    def times(self) -> np.ndarray:
        return self._per_frame("VTKHDF/Steps/Values")

    @property
    def steps(self) -> np.ndarray:
        return self._per_frame("fpmflow/step")

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        with _open_read(self.path) as f:
            n = _committed_frames(f)
            return {name: ds[:n] for name, ds in f["fpmflow/diagnostics"].items()}

    @property
    def metadata(self) -> dict[str, Any]:
        with _open_read(self.path) as f:
            return json.loads(f["fpmflow"].attrs["metadata"])

    def frame(self, i: int) -> dict[str, np.ndarray]:
        """Frame ``i`` (negative counts from the end): position, velocity and the stored fields."""
        with _open_read(self.path) as f:
            n = _committed_frames(f)
            k = operator.index(i)
            if not -n <= k < n:
                raise IndexError(f"frame {i} out of range: {n} frames")
            k %= n
            start = int(f["VTKHDF/Steps/PointOffsets"][k])
            rows = slice(start, start + int(f["VTKHDF/NumberOfPoints"][k]))
            point_data = f["VTKHDF/PointData"]
            out = {
                "position": f["VTKHDF/Points"][rows, : self.dim],
                "velocity": point_data["velocity"][rows, : self.dim],
            }
            out.update({name: point_data[name][rows] for name in self.fields})
            return out

    def _per_frame(self, dataset: str) -> np.ndarray:
        with _open_read(self.path) as f:
            return f[dataset][: _committed_frames(f)]


def _open_read(path: Path) -> h5py.File:
    # Same locking setting as the writer: HDF5 refuses to mix them on one file in one process.
    return h5py.File(path, "r", locking=False)


def _committed_frames(f: h5py.File) -> int:
    """Frames covered by both the commit record and the times (see the module docstring)."""
    return min(int(f["VTKHDF/Steps"].attrs["NSteps"]), len(f["VTKHDF/Steps/Values"]))


def bytes_per_particle_frame(fields: Sequence[str], vtu: bool) -> int:
    """An upper estimate of the bytes one particle adds to one frame on disk: VTKHDF point (3
    float64), velocity (3), vertex offset and connectivity (2 int64), 8 bytes per field; the VTU
    frame (compressed, at most as large) again when ``vtu``."""
    hdf5 = 8 * (3 + 3 + 2 + len(fields))
    return hdf5 * (2 if vtu else 1)


def _create_layout(f: h5py.File, fields: tuple[str, ...], dim: int, spec_json: str, metadata_json: str) -> None:
    root = f.create_group("VTKHDF")
    root.attrs["Version"] = np.array(VTKHDF_VERSION, dtype=np.int64)
    root.attrs["Type"] = np.bytes_("PolyData")  # VTK rejects a variable-length string here
    _create_appendable(root, "NumberOfPoints", np.int64, chunk=_FRAME_CHUNK)
    _create_appendable(root, "Points", np.float64, width=3)
    for topology in TOPOLOGIES:
        group = root.create_group(topology)
        for name in ("NumberOfCells", "NumberOfConnectivityIds"):
            _create_appendable(group, name, np.int64, chunk=_FRAME_CHUNK)
        # Only vertices are used: the other topologies hold one Offsets entry per frame.
        offsets_chunk = _PARTICLE_CHUNK if topology == "Vertices" else _FRAME_CHUNK
        _create_appendable(group, "Offsets", np.int64, chunk=offsets_chunk)
        _create_appendable(group, "Connectivity", np.int64)
    point_data = root.create_group("PointData")
    _create_appendable(point_data, "velocity", np.float64, width=3)
    for name in fields:
        _create_appendable(point_data, name, _field_dtype(name))

    steps = root.create_group("Steps")
    steps.attrs["NSteps"] = np.int64(0)
    _create_appendable(steps, "Values", np.float64, chunk=_FRAME_CHUNK)
    for name in ("PartOffsets", "NumberOfParts", "PointOffsets"):
        _create_appendable(steps, name, np.int64, chunk=_FRAME_CHUNK)
    for name in ("CellOffsets", "ConnectivityIdOffsets"):
        _create_appendable(steps, name, np.int64, width=len(TOPOLOGIES), chunk=_FRAME_CHUNK)
    offsets = steps.create_group("PointDataOffsets")
    for name in ("velocity", *fields):
        _create_appendable(offsets, name, np.int64, chunk=_FRAME_CHUNK)

    ours = f.create_group("fpmflow")
    ours.attrs["format_version"] = np.int64(FORMAT_VERSION)
    ours.attrs["dim"] = np.int64(dim)
    ours.attrs["fields"] = json.dumps(list(fields))
    ours.attrs["metadata"] = metadata_json
    ours.create_dataset("spec", data=spec_json, dtype=h5py.string_dtype())
    _create_appendable(ours, "step", np.int64, chunk=_FRAME_CHUNK)
    ours.create_group("diagnostics")


def _create_appendable(
    group: h5py.Group, name: str, dtype: Any, *, width: int | None = None, chunk: int = _PARTICLE_CHUNK
) -> h5py.Dataset:
    tail = () if width is None else (width,)
    return group.create_dataset(
        name, shape=(0, *tail), maxshape=(None, *tail), dtype=dtype, chunks=(chunk, *tail)
    )


class _Appendable:
    """A growing dataset written through h5py's low-level calls: a frame makes ~40 small
    appends, and the high-level lookup, resize and selection cost ~0.3 ms each (measured:
    17 ms per dam-break frame, most of it this overhead)."""

    def __init__(self, dataset: h5py.Dataset) -> None:
        self._id = dataset.id
        self._dtype = dataset.dtype
        self._tail = dataset.shape[1:]
        self.chunk_bytes = math.prod(dataset.chunks) * dataset.dtype.itemsize

    def put(self, start: int, rows: Any) -> None:
        """Write ``rows`` from row ``start`` on, making ``start + len(rows)`` the new length."""
        rows = np.ascontiguousarray(rows, dtype=self._dtype)
        self._id.set_extent((start + len(rows), *self._tail))
        if len(rows):
            file_space = self._id.get_space()
            file_space.select_hyperslab((start,) + (0,) * len(self._tail), rows.shape)
            self._id.write(h5py.h5s.create_simple(rows.shape), file_space, rows)


def _validated_arrays(data: Mapping[str, Any], dim: int, fields: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The frame's arrays as stored: vectors padded to 3 components, fields in their dtype."""
    expected = ("position", "velocity", *fields)
    unexpected = sorted(set(data) - set(expected))
    if unexpected:
        raise ValueError(f"unexpected field(s) {unexpected}: this writer stores {list(expected)}")
    missing = [name for name in expected if name not in data]
    if missing:
        raise ValueError(f"missing field(s) {missing}")
    position = _padded_vectors(data["position"], "position", dim, None)
    n = len(position)
    arrays = {"position": position, "velocity": _padded_vectors(data["velocity"], "velocity", dim, n)}
    for name in fields:
        arrays[name] = _field_values(data[name], name, n)
    return arrays


def _padded_vectors(values: Any, name: str, dim: int, n: int | None) -> np.ndarray:
    array = np.asarray(values)
    _check_real(array, name)
    if array.ndim != 2 or array.shape[1] != dim or (n is not None and len(array) != n):
        wanted = f"({'N' if n is None else n}, {dim})"
        raise ValueError(f"field {name!r} must have shape {wanted}, got {array.shape}")
    padded = np.zeros((len(array), 3), dtype=np.float64)
    padded[:, :dim] = array
    return padded


def _field_values(values: Any, name: str, n: int) -> np.ndarray:
    array = np.asarray(values)
    if array.shape != (n,):
        raise ValueError(f"field {name!r} must have shape ({n},), got {array.shape}")
    if name not in INTEGER_FIELDS:
        _check_real(array, name)
        return array.astype(np.float64)
    if array.dtype.kind not in "biu":
        raise ValueError(f"field {name!r} must be an integer array, got dtype {array.dtype}")
    stored = array.astype(np.int32)
    if not np.array_equal(stored, array):
        raise ValueError(f"field {name!r} has values outside the int32 range")
    return stored


def _field_dtype(name: str) -> type[np.generic]:
    return np.int32 if name in INTEGER_FIELDS else np.float64


def _check_real(array: np.ndarray, name: str) -> None:
    if array.dtype.kind not in "iuf":
        raise ValueError(f"field {name!r} must be a real number array, got dtype {array.dtype}")


def _real_scalar(value: Any, name: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a real number, got {value!r}") from err


def _checked_dim(dim: int) -> int:
    if dim not in (2, 3):
        raise ValueError(f"dim must be 2 or 3, got {dim!r}")
    return int(dim)


def _checked_fields(fields: Sequence[str]) -> tuple[str, ...]:
    if isinstance(fields, str):
        raise ValueError(f"fields must be a sequence of names, got the string {fields!r}")
    fields = tuple(fields)
    unknown = [name for name in fields if name not in FIELD_NAMES]
    if unknown:
        raise ValueError(f"unknown field(s) {unknown}; known: {list(FIELD_NAMES)}")
    if len(set(fields)) != len(fields):
        raise ValueError(f"fields lists a name twice: {list(fields)}")
    return fields


def _checked_step(step: int) -> int:
    try:
        step = operator.index(step)
    except TypeError as err:
        raise ValueError(f"step must be an integer, got {step!r}") from err
    if step < 0:
        raise ValueError(f"step must be >= 0, got {step}")
    return step


def _checked_json_object(text: str) -> None:
    try:
        parsed = json.loads(text)
    except (TypeError, json.JSONDecodeError) as err:
        raise ValueError(f"spec_json is not valid JSON: {err}") from err
    if not isinstance(parsed, dict):
        raise ValueError("spec_json must encode a JSON object")


def _check_h5_name(name: Any, what: str) -> None:
    if not isinstance(name, str) or not re.fullmatch(r"[^/.][^/]*", name):
        raise ValueError(f"{what} name must be a non-empty string without '/', not starting with '.': {name!r}")


def _to_json(value: Mapping[str, Any]) -> str:
    """JSON text of ``value``; numpy scalars and arrays become plain numbers and lists."""

    def plain(obj: Any) -> Any:
        if isinstance(obj, (np.generic, np.ndarray)):
            return obj.tolist()
        raise TypeError(f"metadata value {obj!r} is not JSON-serialisable")

    return json.dumps(value, default=plain)


def _package_version() -> str:
    try:
        return version("fpmflow")
    except PackageNotFoundError:
        return "unknown"


def _prepare_frames_dir(frames: Path, keep: int) -> None:
    """Create ``frames/`` and remove the VTU frames from ``keep`` on, as results.vtkhdf is overwritten or cut back."""
    frames.mkdir(exist_ok=True)
    for old in frames.glob("*.vtu"):
        if old.stem.isdigit() and int(old.stem) >= keep:
            old.unlink()


def allocate(path: str | os.PathLike[str], size: int) -> None:
    """Make ``path`` hold at least ``size`` allocated bytes (OSError ENOSPC when the disk has not the room)."""
    with open(path, "ab") as f:
        have = os.fstat(f.fileno()).st_size
        if have >= size:
            return
        try:
            os.posix_fallocate(f.fileno(), 0, size)
        except OSError as err:
            if err.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
                raise
            while have < size:  # a filesystem (or libc) without fallocate: write the bytes
                have += f.write(b"\0" * min(size - have, 1 << 20))
            f.flush()


_POINT_ROWS = ("VTKHDF/Points", "VTKHDF/Vertices/Connectivity")


def _cut_back(path: str, node: Any, frames: int, points: int) -> None:
    """Shorten a growing dataset to the rows of the first ``frames`` frames (``points`` particles in all)."""
    if not isinstance(node, h5py.Dataset) or node.maxshape[:1] != (None,):
        return
    full = "/" + path
    if full.endswith("VTKHDF/Vertices/Offsets"):
        rows = points + frames  # NumberOfCells + 1 entries per frame
    elif full.lstrip("/") in _POINT_ROWS or full.startswith("/VTKHDF/PointData/"):
        rows = points
    else:
        rows = frames
    if node.shape[0] > rows:
        node.resize(rows, axis=0)


def _write_pvd(path: Path, entries: Sequence[tuple[float, str]]) -> None:
    """Write the ParaView collection atomically, so readers never see a partial file."""
    root = ET.Element("VTKFile", type="Collection", version="0.1", byte_order="LittleEndian")
    collection = ET.SubElement(root, "Collection")
    for t, file in entries:
        ET.SubElement(collection, "DataSet", timestep=repr(t), group="", part="0", file=file)
    ET.indent(root)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
