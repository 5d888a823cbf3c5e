"""State of 11 preset cases after 30 steps, for bit-for-bit comparisons of two versions (issue 14).

    python benchmarks/preset_states.py OUT.npz                  # this tree (or PYTHONPATH's fpm_core)
    python benchmarks/preset_states.py --compare BEFORE.npz AFTER.npz

Run it once in this tree and once in another version (``git archive REV | tar -x -C DIR``, then
``PYTHONPATH=DIR python benchmarks/preset_states.py ...``) and compare: x, v and ρ of every case must
be identical (``np.array_equal``). One thread, so that the runs do not depend on the machine.
"""

from __future__ import annotations

import argparse

import numba
import numpy as np

CASES = [
    ("dam_fpm", "dam_break", {"method": "fpm"}),
    ("dam_sph", "dam_break", {"method": "sph"}),
    ("still_fpm", "still_water", {"method": "fpm"}),
    ("still_sph", "still_water", {"method": "sph"}),
    ("cavity_re1_eulerian", "cavity", {}),
    ("cavity_re100_lagrangian", "cavity", {"re": 100.0, "frame": "lagrangian"}),
    ("cavity_re400", "cavity", {"re": 400.0}),
    ("poiseuille", "poiseuille", {}),
    ("couette", "couette", {}),
    ("taylor_green", "taylor_green", {}),
    ("elliptical_drop", "elliptical_drop", {}),
]


def dump(path: str, steps: int) -> None:
    import fpm_core
    from fpm_core.presets import preset
    from fpm_core.scene import build_scene
    from fpm_core.solver import FlowSolver
    from fpm_core.timestep import resolve_time_step

    numba.set_num_threads(1)
    print(f"fpm_core from {fpm_core.__file__}")
    states = {}
    for tag, case, params in CASES:
        spec = preset(case, **params)
        scene = build_scene(spec)
        solver = FlowSolver(spec, scene, resolve_time_step(spec, float(scene.h.max())))
        for _ in range(steps):
            solver.step()
        rho, v = solver.predicted()
        states[f"{tag}_x"], states[f"{tag}_v"], states[f"{tag}_rho"] = solver.x.copy(), v.copy(), rho.copy()
        print(f"{tag}: {scene.count} particles, {steps} steps")
    np.savez(path, **states)


def compare(before: str, after: str) -> None:
    a, b = np.load(before), np.load(after)
    if sorted(a.files) != sorted(b.files):
        raise SystemExit(f"different arrays: {sorted(set(a.files) ^ set(b.files))}")
    differ = [k for k in a.files if not np.array_equal(a[k], b[k])]
    print(f"{len(a.files)} arrays, {len(differ)} differ{': ' + ', '.join(differ) if differ else ''}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", nargs="?", help="the .npz to write")
    p.add_argument("--compare", nargs=2, metavar=("BEFORE", "AFTER"))
    p.add_argument("--steps", type=int, default=30)
    args = p.parse_args()
    if args.compare:
        compare(*args.compare)
    elif args.out:
        dump(args.out, args.steps)
    else:
        p.error("give OUT.npz or --compare BEFORE AFTER")


if __name__ == "__main__":
    main()
