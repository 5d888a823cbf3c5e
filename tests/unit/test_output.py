"""ResultWriter / Result round trips, read back with VTK's own readers, and SIGKILL crash safety."""

from __future__ import annotations

import json
import os
import runpy
import signal
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest
import vtk
from vtk.util.numpy_support import vtk_to_numpy

from fpm_core.output import Result, ResultWriter

REPO = Path(__file__).resolve().parents[2]
FIELDS = ("density", "pressure", "kind", "free_surface", "volume", "condition")
COUNTS = (5, 8, 3)  # particles per frame: the count may change between frames
TIMES = (0.0, 0.25, 0.5)
SPEC = {"name": "unit", "time": {"t_end": 1.0}}


def make_frame(k: int, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "position": rng.random((n, 2)),
        "velocity": rng.standard_normal((n, 2)),
        "density": 1000.0 + rng.random(n),
        "pressure": rng.standard_normal(n),
        "kind": rng.integers(0, 3, n),
        "free_surface": rng.random(n) < 0.5,
        "volume": np.full(n, 1e-6 * (k + 1)),
        "condition": rng.random(n) * 10,
    }


@pytest.fixture
def written(tmp_path: Path) -> tuple[Path, list[dict[str, np.ndarray]]]:
    """An output directory with three frames, and the data they were written from."""
    rng = np.random.default_rng(7)
    frames = [make_frame(k, n, rng) for k, n in enumerate(COUNTS)]
    with ResultWriter(
        tmp_path / "out", spec_json=json.dumps(SPEC), dim=2, fields=FIELDS, metadata={"method": "fpm"}
    ) as writer:
        for k, (t, data) in enumerate(zip(TIMES, frames)):
            writer.write_frame(100 * k, t, data, {"kinetic_energy": 0.5 * k, "max_speed": 2.0 + k})
        assert writer.n_frames == 3
    return tmp_path / "out", frames


def test_result_reads_back_everything(written):
    out, frames = written
    result = Result.open(out)
    assert result.path == out / "results.vtkhdf"
    assert result.n_frames == 3 and result.dim == 2
    assert result.fields == FIELDS
    assert result.spec == SPEC
    np.testing.assert_array_equal(result.times, TIMES)
    np.testing.assert_array_equal(result.steps, [0, 100, 200])
    assert result.steps.dtype.kind == "i"
    np.testing.assert_array_equal(result.diagnostics["kinetic_energy"], [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(result.diagnostics["max_speed"], [2.0, 3.0, 4.0])
    assert result.metadata["method"] == "fpm" and result.metadata["status"] == "ok"
    for k, data in enumerate(frames):
        frame = result.frame(k)
        assert set(frame) == {"position", "velocity", *FIELDS}
        for name, expected in data.items():
            np.testing.assert_array_equal(frame[name], expected, err_msg=name)
        assert frame["kind"].dtype.kind == "i" and frame["density"].dtype == np.float64


def test_result_opens_the_file_path_and_negative_indices(written):
    out, frames = written
    result = Result.open(out / "results.vtkhdf")
    np.testing.assert_array_equal(result.frame(-1)["position"], frames[-1]["position"])
    with pytest.raises(IndexError):
        result.frame(3)
    with pytest.raises(IndexError):
        result.frame(-4)


def test_vtkhdf_reader_reads_every_step(written):
    out, frames = written
    reader = vtk.vtkHDFReader()
    reader.SetFileName(str(out / "results.vtkhdf"))
    reader.UpdateInformation()
    assert reader.GetNumberOfSteps() == 3
    info = reader.GetOutputInformation(0)
    assert info.Get(vtk.vtkStreamingDemandDrivenPipeline.TIME_STEPS()) == TIMES
    for k, data in enumerate(frames):
        reader.SetStep(k)
        reader.Update()
        _check_vtk_particles(reader.GetOutput(), data)
    reader.UpdateTimeStep(TIMES[1])
    _check_vtk_particles(reader.GetOutput(), frames[1])


def test_vtu_frames_and_pvd(written):
    out, frames = written
    datasets = ET.parse(out / "results.pvd").getroot().find("Collection").findall("DataSet")
    assert [float(d.get("timestep")) for d in datasets] == list(TIMES)
    assert [d.get("file") for d in datasets] == [f"frames/{k}.vtu" for k in range(3)]
    assert {d.get("part") for d in datasets} == {"0"}
    for d, data in zip(datasets, frames):
        reader = vtk.vtkXMLUnstructuredGridReader()
        reader.SetFileName(str(out / d.get("file")))
        reader.Update()
        grid = reader.GetOutput()
        _check_vtk_particles(grid, data)
        assert {grid.GetCellType(i) for i in range(grid.GetNumberOfCells())} == {vtk.VTK_VERTEX}


def test_vtu_can_be_switched_off(tmp_path):
    with ResultWriter(tmp_path, spec_json="{}", dim=2, fields=(), vtu=False) as writer:
        writer.write_frame(0, 0.0, {"position": np.zeros((2, 2)), "velocity": np.zeros((2, 2))}, {})
    assert not (tmp_path / "frames").exists() and not (tmp_path / "results.pvd").exists()
    assert Result.open(tmp_path).n_frames == 1


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"densty": np.zeros(4)}, "densty"),  # unknown name
        ({"density": None}, "density"),  # missing field (dropped below)
        ({"density": np.zeros(3)}, "density"),  # wrong length
        ({"velocity": np.zeros((4, 3))}, "velocity"),  # wrong dimension
        ({"position": np.zeros(4)}, "position"),  # not (N, dim)
        ({"kind": np.zeros(4)}, "kind"),  # float where an integer field is expected
        ({"pressure": np.array(["a"] * 4)}, "pressure"),  # not numbers
    ],
)
def test_bad_frames_are_rejected_with_the_field_name(tmp_path, change, message):
    def valid() -> dict[str, np.ndarray]:
        return {
            "position": np.zeros((4, 2)),
            "velocity": np.zeros((4, 2)),
            "density": np.ones(4),
            "pressure": np.zeros(4),
            "kind": np.zeros(4, dtype=int),
        }

    writer = ResultWriter(tmp_path, spec_json="{}", dim=2, fields=("density", "pressure", "kind"))
    bad = {name: value for name, value in (valid() | change).items() if value is not None}
    with pytest.raises(ValueError, match=message):
        writer.write_frame(0, 0.0, bad, {})
    # Validation happens before any write, so the writer stays usable.
    writer.write_frame(0, 0.0, valid(), {})
    writer.close()
    assert Result.open(tmp_path).n_frames == 1


def test_bad_writer_arguments_and_diagnostics(tmp_path):
    with pytest.raises(ValueError, match="bogus"):
        ResultWriter(tmp_path, spec_json="{}", dim=2, fields=("bogus",))
    with pytest.raises(ValueError, match="spec_json"):
        ResultWriter(tmp_path, spec_json="{not json", dim=2, fields=())
    writer = ResultWriter(tmp_path, spec_json="{}", dim=2, fields=())
    particles = {"position": np.zeros((1, 2)), "velocity": np.zeros((1, 2))}
    writer.write_frame(0, 0.0, particles, {"e": 1.0})
    with pytest.raises(ValueError, match="missing \\['e'\\]"):
        writer.write_frame(1, 1.0, particles, {"f": 1.0})
    with pytest.raises(ValueError, match="increase"):
        writer.write_frame(1, 0.0, particles, {"e": 1.0})
    writer.close()


def test_exception_in_with_block_is_recorded(tmp_path):
    with pytest.raises(RuntimeError), ResultWriter(tmp_path, spec_json="{}", dim=2, fields=()):
        raise RuntimeError("diverged")
    metadata = Result.open(tmp_path).metadata
    assert metadata["status"] == "error" and "diverged" in metadata["error"]


def test_close_merges_final_metadata(tmp_path):
    writer = ResultWriter(tmp_path, spec_json="{}", dim=2, fields=(), metadata={"method": "fpm"})
    assert Result.open(tmp_path).metadata["status"] == "running"
    writer.close({"wall_s": np.float64(1.5), "n_steps": np.int64(7)})  # numpy scalars are fine
    metadata = Result.open(tmp_path).metadata
    assert {"version", "created"} <= set(metadata)
    assert metadata["status"] == "ok" and metadata["method"] == "fpm"
    assert metadata["wall_s"] == 1.5 and metadata["n_steps"] == 7


def test_vtkhdf_layout(written):
    out, _ = written
    with h5py.File(out / "results.vtkhdf", "r") as f:
        root = f["VTKHDF"]
        assert root.attrs["Type"] == b"PolyData" and root.attrs["Version"].tolist() == [2, 2]
        assert not root.attrs.get_id("Type").get_type().is_variable_str()
        for topology in ("Vertices", "Lines", "Polygons", "Strips"):
            assert set(root[topology]) == {"NumberOfCells", "NumberOfConnectivityIds", "Offsets", "Connectivity"}
        assert root["Steps"].attrs["NSteps"] == 3
        assert root["Steps/CellOffsets"].shape == (3, 4)
        assert f["fpmflow"].attrs["dim"] == 2


# --- crash safety -------------------------------------------------------------------------

CHILD = textwrap.dedent(
    """
    import os, signal, sys, time
    import numpy as np
    import fpm_core.output as output

    def expected(k):
        n = 50 + 7 * k
        x = np.arange(n, dtype=float)
        data = {"position": np.c_[x, x + k], "velocity": np.c_[x * 0 + k, -x],
                "density": x + 1000.0 * k, "kind": (np.arange(n) + k) % 4}
        return data, {"e": float(k)}

    def die_on_call(module_or_obj, name, nth):
        # SIGKILL ourselves right after the nth call of module_or_obj.name
        original, calls = getattr(module_or_obj, name), []
        def wrapper(*args):
            original(*args)
            calls.append(1)
            if len(calls) == nth:
                os.kill(os.getpid(), signal.SIGKILL)
        setattr(module_or_obj, name, wrapper)

    if __name__ == "__main__":
        out_dir, mode = sys.argv[1], sys.argv[2]
        writer = output.ResultWriter(out_dir, spec_json="{}", dim=2, fields=["density", "kind"])
        for k in range(4):
            writer.write_frame(k, 0.1 * k, *expected(k))
        if mode == "between_frames":
            print("wrote 3", flush=True)
            time.sleep(60)
        elif mode == "mid_data":
            die_on_call(output._Appendable, "put", 10)   # part of frame 4's data written, nothing flushed
        else:
            die_on_call(writer._file, "flush", {"after_data": 1, "after_commit": 2, "after_time": 3}[mode])
        writer.write_frame(4, 0.4, *expected(4))
    """
)


@pytest.fixture
def child_script(tmp_path: Path) -> Path:
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    return script


def _run_child(script: Path, out: Path, mode: str) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    process = subprocess.Popen(
        [sys.executable, str(script), str(out), mode], stdout=subprocess.PIPE, text=True, env=env
    )
    if mode == "between_frames":
        assert process.stdout.readline().strip() == "wrote 3"
        process.send_signal(signal.SIGKILL)
    process.communicate(timeout=60)
    assert process.returncode == -signal.SIGKILL


@pytest.mark.parametrize(
    ("mode", "frames", "vtk_steps"),
    [
        ("between_frames", 4, 4),
        ("mid_data", 4, 4),
        ("after_data", 4, 4),
        ("after_commit", 4, 5),  # VTK already lists frame 4 (complete data, time still 0.0)
        ("after_time", 5, 5),  # frame 4 complete; only its VTU copy is missing
    ],
)
def test_sigkill_leaves_completed_frames_readable(tmp_path, child_script, mode, frames, vtk_steps):
    out = tmp_path / "out"
    _run_child(child_script, out, mode)
    expected = runpy.run_path(str(child_script))["expected"]

    result = Result.open(out)
    assert result.n_frames == frames
    np.testing.assert_allclose(result.times, 0.1 * np.arange(frames))
    np.testing.assert_array_equal(result.steps, np.arange(frames))
    np.testing.assert_array_equal(result.diagnostics["e"], np.arange(frames))
    assert result.metadata["status"] == "running"  # never closed
    for k in range(frames):
        data, _ = expected(k)
        frame = result.frame(k)
        for name, values in data.items():
            np.testing.assert_array_equal(frame[name], values, err_msg=f"frame {k} {name}")

    reader = vtk.vtkHDFReader()
    reader.SetFileName(str(out / "results.vtkhdf"))
    reader.UpdateInformation()
    assert reader.GetNumberOfSteps() == vtk_steps
    for k in range(vtk_steps):
        reader.SetStep(k)
        reader.Update()
        _check_vtk_particles(reader.GetOutput(), expected(k)[0])

    datasets = ET.parse(out / "results.pvd").getroot().find("Collection").findall("DataSet")
    assert [d.get("file") for d in datasets] == [f"frames/{k}.vtu" for k in range(4)]


def _check_vtk_particles(data: vtk.vtkDataSet, expected: dict[str, np.ndarray]) -> None:
    """Points (z = 0), one vertex cell per particle and the point arrays, against ``expected``."""
    n = len(expected["position"])
    assert data.GetNumberOfPoints() == n and data.GetNumberOfCells() == n
    points = vtk_to_numpy(data.GetPoints().GetData())
    np.testing.assert_array_equal(points[:, :2], expected["position"])
    np.testing.assert_array_equal(points[:, 2], 0.0)
    if isinstance(data, vtk.vtkPolyData):
        assert data.GetNumberOfVerts() == n
        np.testing.assert_array_equal(vtk_to_numpy(data.GetVerts().GetConnectivityArray()), np.arange(n))
    point_data = data.GetPointData()
    velocity = vtk_to_numpy(point_data.GetArray("velocity"))
    assert velocity.shape == (n, 3)
    np.testing.assert_array_equal(velocity[:, :2], expected["velocity"])
    np.testing.assert_array_equal(velocity[:, 2], 0.0)
    for name in set(expected) - {"position", "velocity"}:
        array = point_data.GetArray(name)
        assert array is not None and array.GetNumberOfComponents() == 1, name
        np.testing.assert_array_equal(vtk_to_numpy(array), expected[name], err_msg=name)
    if "kind" in expected:
        assert point_data.GetArray("kind").GetDataType() in (vtk.VTK_INT, vtk.VTK_LONG_LONG, vtk.VTK_LONG)


# --- full disk ----------------------------------------------------------------------------

FILL_CHILD = textwrap.dedent(
    """
    import errno, os, sys
    import numpy as np
    from fpm_core.output import ResultWriter

    out_dir, filler, n, vtu = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4] == "vtu"
    rng = np.random.default_rng(0)
    writer = ResultWriter(out_dir, spec_json="{}", dim=2, fields=["density"], vtu=vtu)
    k = 0
    try:
        while k < 100_000:
            if k == 3 and filler != "-":  # another process takes every free byte
                with open(filler, "wb") as f:
                    try:
                        while True:
                            f.write(b"x" * 65536)
                            f.flush()
                    except OSError as exc:
                        assert exc.errno == errno.ENOSPC
            writer.write_frame(k, float(k), {"position": rng.random((n, 2)), "velocity": rng.random((n, 2)),
                                             "density": rng.random(n)}, {"e": 1.0})
            k += 1
    except (OSError, RuntimeError) as exc:
        print("failed after", k, "ENOSPC" if "No space left on device" in str(exc) or "errno = 28" in str(exc)
              else repr(exc), flush=True)
    writer.close({"status": "stopped"})
    del writer
    import gc; gc.collect()
    print("closed", flush=True)
    """
)


@pytest.mark.parametrize("n, vtu, filler", [(300, True, False), (3000, False, False), (300, True, True),
                                            (3000, False, True)])
def test_a_full_disk_stops_the_writer_cleanly(small_disk, tmp_path, n, vtu, filler):
    """Frames written until ENOSPC (by this writer or by another process) stay readable, the file
    closes with its metadata (HDF5 alone segfaults the process here: it cannot close a file whose
    flush met ENOSPC), and no helper file is left behind."""
    disk = small_disk(4)
    script = tmp_path / "fill.py"
    script.write_text(FILL_CHILD)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    out = disk / "run"
    proc = subprocess.run([sys.executable, str(script), str(out), str(disk / "filler") if filler else "-", str(n),
                           "vtu" if vtu else "hdf5"], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    failed_line, closed_line = proc.stdout.splitlines()
    assert failed_line.endswith("ENOSPC") and closed_line == "closed", proc.stdout
    written = int(failed_line.split()[2])
    assert written >= (3 if filler else 1)
    result = Result.open(out)
    assert result.metadata["status"] == "stopped"
    assert written <= result.n_frames <= written + 1  # the failed frame may be complete in HDF5 but not as VTU
    assert result.frame(written - 1)["density"].shape == (n,)
    assert not (out / ".headroom").exists()
    if vtu:
        names = sorted(os.listdir(out / "frames"))
        assert names == sorted(f"{k}.vtu" for k in range(written))  # no torn .tmp file
        assert ET.parse(out / "results.pvd").getroot().find("Collection") is not None


def test_allocate_writes_the_bytes_where_fallocate_is_unsupported(tmp_path, monkeypatch):
    """Some filesystems (and libcs) answer posix_fallocate with EOPNOTSUPP: the bytes are written instead."""
    import errno

    from fpm_core.output import allocate

    def unsupported(fd, offset, length):
        raise OSError(errno.EOPNOTSUPP, "Operation not supported")

    monkeypatch.setattr(os, "posix_fallocate", unsupported)
    path = tmp_path / "room"
    allocate(path, 3 * 2**20 + 5)
    assert path.stat().st_size == 3 * 2**20 + 5
    assert path.stat().st_blocks * 512 >= 3 * 2**20  # real blocks, not a sparse file
    allocate(path, 1024)  # already large enough: unchanged
    assert path.stat().st_size == 3 * 2**20 + 5
