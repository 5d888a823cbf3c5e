"""Solver throughput: particle-steps per second of full steps of a preset, after warm-up."""

from __future__ import annotations

import os
import platform
import time

import numba

from .presets import preset
from .scene import build_scene
from .solver import FlowSolver
from .timestep import resolve_time_step


def bench(case: str, method: str, resolution: int, steps: int, threads: int | None = None, **params) -> dict:
    """Time ``steps`` solver steps (compilation and set-up measured separately); ``params``: more preset parameters."""
    if threads is not None:
        numba.set_num_threads(threads)
    t0 = time.perf_counter()
    spec = preset(case, method=method, resolution=resolution, **params)
    scene = build_scene(spec)
    solver = FlowSolver(spec, scene, resolve_time_step(spec, float(scene.h.max())))
    t1 = time.perf_counter()
    solver.step()  # compiles, or loads the cache
    t2 = time.perf_counter()
    for _ in range(steps):
        solver.step()
    wall = time.perf_counter() - t2
    return {
        "case": case,
        "method": method,
        "particles": scene.count,
        "steps": steps,
        "threads": numba.get_num_threads(),
        "setup_s": t1 - t0,
        "warmup_s": t2 - t1,
        "wall_s": wall,
        "particle_steps_per_s": scene.count * steps / wall,
    }


def profile_passes(spec, steps: int) -> tuple[list[tuple[str, float]], float, int]:
    """Wall time of each pass of ``spec``'s plan over ``steps`` steps after one warm-up step.

    Returns ([(pass key, seconds)], seconds of the whole steps, particles); the whole includes what
    no pass holds (the leapfrog, the checks, after-kick corrections).
    """
    scene = build_scene(spec)
    solver = FlowSolver(spec, scene, resolve_time_step(spec, float(scene.h.max())))
    solver.step()  # compiles, or loads the cache
    solver.pass_seconds = {}
    start = time.perf_counter()
    for _ in range(steps):
        solver.step()
    total = time.perf_counter() - start
    return list(solver.pass_seconds.items()), total, scene.count


def machine_description() -> str:
    """CPU core count and model (Linux /proc/cpuinfo), else the platform's processor name."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            model = next((line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")), model)
    except OSError:
        pass
    return f"{os.cpu_count()} cores, {model}"
