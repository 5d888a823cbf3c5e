"""Checkpoints: the state a run continues from exactly, written atomically.

``<out_dir>/checkpoint.npz`` (NumPy ``.npz``, no pickles) holds every array of the solver
(``FlowSolver.state()``: positions, velocities, densities, the leapfrog half-step state, the
neighbour list and the displacement that decides its next rebuild, stabiliser state…) and one
JSON record ``meta``: the spec, dt, step, time, and how many frames the results file held when
it was written. A resumed run truncates the results file to those frames and steps on from
there; every kernel is deterministic (each parallel loop writes its own rows, the reductions
are serial), so the frames it writes are those of an uninterrupted run, bit for bit.

Atomic: written to a temporary file, fsync'ed, renamed over the previous checkpoint, and the
directory fsync'ed, so a crash at any point leaves the previous or the new checkpoint, whole.
The results file is fsync'ed before, so the frames a checkpoint counts are on disk too.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .spec import CaseSpec, CheckpointSpec

CHECKPOINT_NAME = "checkpoint.npz"
FORMAT_VERSION = 1
RESUMABLE_FIELDS = (("time", "t_end"), ("output", "checkpoint"))
"""Spec fields a resume may change: t_end (to continue a run further) and the checkpoint cadence."""
_TUPLE_SEPARATOR = "#"


@dataclass(frozen=True)
class Checkpoint:
    spec_json: str
    dt: float
    step: int
    t: float
    frames: int
    """Frames in the results file at this step (frame 0 is the initial state)."""
    solver_state: dict[str, object]


def checkpoint_path(out_dir: str | os.PathLike[str]) -> Path:
    return Path(out_dir) / CHECKPOINT_NAME


def write_checkpoint(out_dir: str | os.PathLike[str], checkpoint: Checkpoint) -> None:
    """Replace ``out_dir/checkpoint.npz`` atomically (temporary file, fsync, rename, fsync of the directory)."""
    arrays, numbers = {}, {}
    for name, value in checkpoint.solver_state.items():
        if isinstance(value, np.ndarray):
            arrays[name] = value
        elif isinstance(value, tuple):
            arrays.update({f"{name}{_TUPLE_SEPARATOR}{k}": a for k, a in enumerate(value)})
            numbers[name] = {"tuple": len(value)}
        else:
            numbers[name] = value.item() if isinstance(value, np.generic) else value
    meta = {"format_version": FORMAT_VERSION, "spec": checkpoint.spec_json, "dt": checkpoint.dt,
            "step": checkpoint.step, "t": checkpoint.t, "frames": checkpoint.frames, "numbers": numbers}
    target = checkpoint_path(out_dir)
    tmp = target.with_name(f".{target.name}.tmp")
    with open(tmp, "wb") as f:
        np.savez(f, meta=np.array(json.dumps(meta)), **{f"state/{k}": v for k, v in arrays.items()})
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, target)
    _fsync_directory(target.parent)


def read_checkpoint(out_dir: str | os.PathLike[str]) -> Checkpoint | None:
    """The checkpoint in ``out_dir``, or None if there is none."""
    path = checkpoint_path(out_dir)
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{path}: checkpoint format {meta.get('format_version')}, this fpmflow reads "
                             f"{FORMAT_VERSION}")
        arrays = {key.removeprefix("state/"): data[key] for key in data.files if key.startswith("state/")}
    state: dict[str, object] = {}
    for name, value in meta["numbers"].items():
        if isinstance(value, dict):
            state[name] = tuple(arrays.pop(f"{name}{_TUPLE_SEPARATOR}{k}") for k in range(value["tuple"]))
        else:
            state[name] = value
    state.update(arrays)
    return Checkpoint(meta["spec"], meta["dt"], meta["step"], meta["t"], meta["frames"], state)


def spec_differences(saved: CaseSpec, spec: CaseSpec) -> list[str]:
    """``path: saved → new`` for every field that differs, except those a resume may change."""
    out: list[str] = []
    _compare(saved.model_dump(mode="json"), spec.model_dump(mode="json"), (), out)
    return out


def _compare(a, b, path: tuple, out: list[str]) -> None:
    if path in RESUMABLE_FIELDS:
        return
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            _compare(a.get(key), b.get(key), (*path, key), out)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for k, (x, y) in enumerate(zip(a, b)):
            _compare(x, y, (*path, str(k)), out)
    elif a != b:
        out.append(f"{'.'.join(path)}: {json.dumps(a)} → {json.dumps(b)}")


def checked_for_resume(out_dir: str | os.PathLike[str], spec: CaseSpec, dt: float) -> Checkpoint | None:
    """The checkpoint to continue ``spec`` from, or None; ValueError saying why it cannot be used."""
    saved = read_checkpoint(out_dir)
    if saved is None:
        return None
    saved_spec = CaseSpec.model_validate_json(saved.spec_json)
    differences = spec_differences(saved_spec, spec)
    if differences:
        raise ValueError(f"cannot resume {out_dir}: the spec differs from the checkpoint's (only time.t_end and "
                         f"output.checkpoint may change): " + "; ".join(differences))
    if dt != saved.dt:
        raise ValueError(f"cannot resume {out_dir}: time step {dt!r} s differs from the checkpoint's {saved.dt!r} s")
    if spec.time.t_end < saved.t:
        raise ValueError(f"cannot resume {out_dir}: time.t_end = {spec.time.t_end:g} s is before the checkpoint "
                         f"(t = {saved.t:.6g} s); t_end may only be raised")
    return saved


class CheckpointClock:
    """Says when a checkpoint is due: every N steps and/or S seconds of wall time since the last."""

    def __init__(self, cadence: CheckpointSpec | None, step: int):
        self.cadence = cadence
        self.last_step = step
        self.last_time = time.perf_counter()

    def due(self, step: int) -> bool:
        c = self.cadence
        if c is None:
            return False
        return ((c.every_steps is not None and step - self.last_step >= c.every_steps) or
                (c.every_seconds is not None and time.perf_counter() - self.last_time >= c.every_seconds))

    def saved(self, step: int) -> None:
        self.last_step, self.last_time = step, time.perf_counter()


def _fsync_directory(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
