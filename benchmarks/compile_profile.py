"""What a fresh process compiles before its first solver step (issue 14): Numba's compile events as a tree.

    NUMBA_CACHE_DIR=$(mktemp -d) python benchmarks/compile_profile.py [--case poiseuille] [--resolution 40]

Run with an empty ``NUMBA_CACHE_DIR`` to see the cold start (with a filled one nothing is
compiled). Prints the wall time to the end of the first step, the process CPU time (on a
shared machine the nearer estimate of an idle machine's wall time: Numba compiles on one
thread), the number of compilations, and each compilation above ``--min-s`` seconds with the
ones nested in it (inclusive wall times); arguments typed as literals are shown, as each
literal value is a specialisation of its own.
"""

from __future__ import annotations

import argparse
import resource
import time

START = time.perf_counter()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--case", default="poiseuille")
    p.add_argument("--method", default="fpm")
    p.add_argument("--resolution", type=int, default=40)
    p.add_argument("--depth", type=int, default=2, help="nesting levels shown")
    p.add_argument("--min-s", type=float, default=0.2, help="compilations shorter than this are not shown")
    args = p.parse_args()

    from numba.core import event

    recorder = event.RecordingListener()
    event.register("numba:compile", recorder)
    from fpm_core.presets import preset
    from fpm_core.scene import build_scene
    from fpm_core.solver import FlowSolver
    from fpm_core.timestep import resolve_time_step

    imported = time.perf_counter()
    spec = preset(args.case, method=args.method, resolution=args.resolution)
    scene = build_scene(spec)
    FlowSolver(spec, scene, resolve_time_step(spec, float(scene.h.max()))).step()
    done = time.perf_counter()
    usage = resource.getrusage(resource.RUSAGE_SELF)

    stack, lines = [], []
    for stamp, ev in recorder.buffer:
        if ev.is_start:
            stack.append((stamp, len(lines)))
            lines.append(None)
        else:
            begun, slot = stack.pop()
            lines[slot] = (len(stack), stamp - begun, ev.data["dispatcher"].py_func.__qualname__, str(ev.data["args"]))
    print(f"{args.case} ({args.method}, resolution {args.resolution}): imports {imported - START:.1f} s, end of the "
          f"first step {done - START:.1f} s wall, {usage.ru_utime + usage.ru_stime:.1f} s process CPU, "
          f"{len(lines)} compilations")
    for depth, seconds, name, types in lines:
        if depth <= args.depth and seconds >= args.min_s:
            print(f"{'  ' * depth}{seconds:7.2f} s  {name}{'  ' + types if 'Literal' in types else ''}")


if __name__ == "__main__":
    main()
