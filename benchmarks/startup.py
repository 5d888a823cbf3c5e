"""Cold and warm start: a fresh process to its first operator call and its first solver step.

    python benchmarks/startup.py

"cold" runs against a copy of ``fpm_core`` without its ``__pycache__`` (so Numba compiles
every kernel it needs), "warm" runs the same process again on the filled cache of that copy.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import fpm_core

PROBES = {
    "first approximate (FPM, 1000 points)": """
import numpy as np
from fpm_core import approximate
x = np.random.default_rng(0).random((1000, 2))
approximate(x, np.full(1000, 1e-3), x[:, 0], 0.05, method="fpm")
""",
    "first solver step (Poiseuille, FPM, 20 across)": """
import tempfile
from fpm_core import preset, run
spec = preset("poiseuille", resolution=20, t_end=1e-4)
spec = spec.model_copy(update={"output": spec.output.model_copy(update={"vtu": False})})
run(spec, tempfile.mkdtemp())
""",
}


def _timed(code: str, path: Path) -> float:
    wrapped = (f"import time\nt0 = time.perf_counter()\n{code}\n"
               f"import fpm_core\nassert fpm_core.__file__.startswith({str(path)!r})\nprint(time.perf_counter() - t0)")
    env = {**os.environ, "PYTHONPATH": str(path)}
    out = subprocess.run([sys.executable, "-c", wrapped], env=env, cwd=path, capture_output=True, text=True,
                         check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> int:
    source = Path(fpm_core.__file__).parent
    print("| probe | cold s | warm s |")
    print("|---|---|---|")
    for name, code in PROBES.items():
        with tempfile.TemporaryDirectory() as tmp:
            shutil.copytree(source, Path(tmp) / "fpm_core", ignore=shutil.ignore_patterns("__pycache__"))
            cold = _timed(code, Path(tmp))
            warm = _timed(code, Path(tmp))
        print(f"| {name} | {cold:.1f} | {warm:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
