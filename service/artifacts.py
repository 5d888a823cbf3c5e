"""A job's result files: what exists, what is complete, and the ParaView bundle (vtu.zip).

Only names this module builds are ever opened: ``results.vtkhdf``, ``results.pvd`` and
``frames/<k>.vtu`` for the integers ``k`` found by listing ``frames/``, and for a study job
the names in :data:`STUDY_FILES`. No part of a request path is joined to a filesystem path,
and symlinks are never followed.
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from .disk import is_disk_full

HDF5_NAME = "results.vtkhdf"
PVD_NAME = "results.pvd"
FRAMES_DIR = "frames"
ZIP_NAME = "vtu.zip"
FRAME_FILE = re.compile(r"^([0-9]{1,9})\.vtu$")
JOB_ID = re.compile(r"^[0-9a-f]{32}$")

STUDY_FILES: dict[str, str] = {  # a study job's report files -> media type (fpm_core.report.RESULT_FILES)
    "summary.md": "text/markdown; charset=utf-8",
    "results.csv": "text/csv; charset=utf-8",
    "pareto.png": "image/png",
}


@dataclass(frozen=True)
class FileInfo:
    path: Path
    size: int
    mtime: float


def regular_file(path: Path) -> FileInfo | None:
    try:
        st = os.lstat(path)
    except OSError:
        return None
    if not stat.S_ISREG(st.st_mode):
        return None
    return FileInfo(path, st.st_size, st.st_mtime)


def job_dir(jobs_dir: Path, job_id: str) -> Path:
    if not JOB_ID.match(job_id):
        raise ValueError("not a job id")
    return jobs_dir / job_id


def hdf5_file(jdir: Path) -> FileInfo | None:
    return regular_file(jdir / HDF5_NAME)


def pvd_file(jdir: Path) -> FileInfo | None:
    return regular_file(jdir / PVD_NAME)


def study_files(jdir: Path) -> dict[str, FileInfo]:
    """The report files of a study job that exist (regular files), in STUDY_FILES order."""
    out = {}
    for name in STUDY_FILES:  # the module's own names; never the request's string
        info = regular_file(jdir / name)
        if info is not None:
            out[name] = info
    return out


def study_file(jdir: Path, name: str) -> FileInfo | None:
    """One report file of a study job, if ``name`` is one of STUDY_FILES and it exists."""
    return study_files(jdir).get(name)


def _vtu_complete(info: FileInfo) -> bool:
    """A frame counts once its XML is closed (a worker killed mid-write leaves a torn file)."""
    if info.size < 16:
        return False
    try:
        with open(info.path, "rb") as f:
            f.seek(max(0, info.size - 256))
            return b"</VTKFile>" in f.read()
    except OSError:
        return False


def frames(jdir: Path) -> dict[int, FileInfo]:
    """Complete VTU frames by index (``frames/3.vtu`` and ``frames/000003.vtu`` are both frame 3)."""
    fdir = jdir / FRAMES_DIR
    try:
        if not stat.S_ISDIR(os.lstat(fdir).st_mode):
            return {}
        names = os.listdir(fdir)
    except OSError:
        return {}
    out: dict[int, FileInfo] = {}
    for name in names:
        m = FRAME_FILE.match(name)
        if not m:
            continue
        k = int(m.group(1))
        info = regular_file(fdir / name)
        if info is not None and k not in out and _vtu_complete(info):
            out[k] = info
    return dict(sorted(out.items()))


def _pvd_times(jdir: Path) -> dict[str, float]:
    """file name (as in frames/) -> time, from the solver's results.pvd when it is readable."""
    info = pvd_file(jdir)
    if info is None:
        return {}
    try:
        root = ET.parse(info.path).getroot()
    except (ET.ParseError, OSError):
        return {}
    out = {}
    for ds in root.iter("DataSet"):
        name = os.path.basename(ds.get("file", ""))
        try:
            out[name] = float(ds.get("timestep", ""))
        except ValueError:
            continue
    return out


def _hdf5_times(jdir: Path) -> list[float]:
    try:
        import h5py

        with h5py.File(jdir / HDF5_NAME, "r", locking=False) as f:
            return [float(v) for v in f["VTKHDF/Steps/Values"][()]]
    except Exception:
        return []


def frame_times(jdir: Path, found: dict[int, FileInfo]) -> dict[int, float]:
    by_name = _pvd_times(jdir)
    h5 = None
    out = {}
    for k, info in found.items():
        if info.path.name in by_name:
            out[k] = by_name[info.path.name]
            continue
        if h5 is None:
            h5 = _hdf5_times(jdir)
        out[k] = h5[k] if k < len(h5) else float(k)
    return out


def pvd_text(found: dict[int, FileInfo], times: dict[int, float]) -> str:
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    for k, info in found.items():
        lines.append(f'    <DataSet timestep="{times.get(k, float(k))!r}" group="" part="0" '
                     f'file={quoteattr(FRAMES_DIR + "/" + info.path.name)}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    return "\n".join(lines)


def build_zip(jdir: Path, dest: Path) -> Path:
    """Write ``results.pvd`` (listing the complete frames, with their times) and every
    complete ``frames/*.vtu`` into ``dest`` (atomically: temp file + rename)."""
    found = frames(jdir)
    times = frame_times(jdir, found)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".vtu-", suffix=".zip.part", dir=dest.parent)
    try:
        with os.fdopen(fd, "wb") as raw, zipfile.ZipFile(raw, "w", compression=zipfile.ZIP_DEFLATED,
                                                         compresslevel=1) as zf:
            zf.writestr(PVD_NAME, pvd_text(found, times))
            for info in found.values():
                zf.write(info.path, f"{FRAMES_DIR}/{info.path.name}")
        os.replace(tmp, dest)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return dest


def remove_job_files(data_dir: Path, jobs_dir: Path, cache_dir: Path, job_id: str) -> None:
    """Delete a job's directory (renamed into trash/ first, so a crash leaves no half tree)."""
    trash = data_dir / "trash"
    for src in (job_dir(jobs_dir, job_id), cache_dir / job_id):
        target = trash / f"{job_id}-{uuid.uuid4().hex[:8]}"
        try:
            trash.mkdir(parents=True, exist_ok=True)
            os.replace(src, target)
        except FileNotFoundError:  # none, or a concurrent request moved it first
            continue
        except OSError as exc:
            if not is_disk_full(exc):
                raise
            target = src  # no room for trash/'s new entry: delete in place
        shutil.rmtree(target, ignore_errors=True)


def empty_trash(data_dir: Path) -> None:
    trash = data_dir / "trash"
    if trash.is_dir():
        for entry in trash.iterdir():
            shutil.rmtree(entry, ignore_errors=True) if entry.is_dir() else entry.unlink(missing_ok=True)
