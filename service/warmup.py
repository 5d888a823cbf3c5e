"""``python -m service.warmup``: compile (and cache) the solver's Numba kernels ahead of time.

Runs every preset with every method for a few steps at a tiny resolution in a temporary
directory. With Numba's on-disk cache (``cache=True``; ``NUMBA_CACHE_DIR`` chooses where),
later processes — the service's workers — load the compiled code instead of compiling it.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time


def warm(verbose: bool = True) -> float:
    import fpm_core

    t0 = time.perf_counter()
    methods = ("fpm", "cspm", "sph")
    with tempfile.TemporaryDirectory(prefix="fpmflow-warmup-") as tmp:
        for name in fpm_core.preset_names():
            known = fpm_core.preset_parameters(name) if hasattr(fpm_core, "preset_parameters") else {}
            for method in methods if "method" in known else (None,):
                params = {k: v for k, v in (("method", method), ("resolution", 10), ("t_end", 5e-4))
                          if k in known and v is not None}
                spec = fpm_core.preset(name, **params)
                t1 = time.perf_counter()
                fpm_core.run(spec, f"{tmp}/{name}-{method}")
                if verbose:
                    print(f"warm-up {name} {method or ''}: {time.perf_counter() - t1:.1f} s", file=sys.stderr)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    argparse.ArgumentParser(prog="python -m service.warmup", description=__doc__.splitlines()[0]).parse_args(argv)
    print(f"Numba kernels warmed up in {warm():.1f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
