"""Run (or resume) a spec in this process and SIGKILL it at a chosen point: a test helper.

    python interrupted_run.py SPEC.json OUT_DIR [--resume] [--kill PHASE N]

PHASE says where the N-th event kills the process: ``step`` (mid-step: after the kick of
the half-step state, before the drift and the step count), ``frame`` (after the N-th of the ~40 dataset
appends of the frames), ``checkpoint`` (a checkpoint written to its temporary file, not yet
renamed), ``renamed`` (just after a checkpoint replaced the previous one).
"""

import argparse
import os
import signal
import sys
from pathlib import Path

import fpm_core
from fpm_core import output, solver
from fpm_core.spec import CaseSpec


def killer(n: int):
    count = 0

    def tick():
        nonlocal count
        count += 1
        if count == n:
            os.kill(os.getpid(), signal.SIGKILL)

    return tick


def arm(phase: str, n: int) -> None:
    tick = killer(n)
    if phase == "step":
        kick = solver._kick

        def kick_then_tick(*args):
            kick(*args)
            tick()

        solver._kick = kick_then_tick
    elif phase == "frame":
        put = output._Appendable.put

        def put_then_tick(self, start, rows):
            put(self, start, rows)
            tick()

        output._Appendable.put = put_then_tick
    elif phase in ("checkpoint", "renamed"):
        replace = os.replace

        def replace_around_tick(src, dst):
            is_checkpoint = str(src).endswith(".checkpoint.npz.tmp")
            if is_checkpoint and phase == "checkpoint":
                tick()
            replace(src, dst)
            if is_checkpoint and phase == "renamed":
                tick()

        os.replace = replace_around_tick
    else:
        raise SystemExit(f"unknown phase {phase!r}")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("spec", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--kill", nargs=2, metavar=("PHASE", "N"))
    args = ap.parse_args()
    if args.kill:
        arm(args.kill[0], int(args.kill[1]))
    fpm_core.run(CaseSpec.model_validate_json(args.spec.read_text()), args.out, resume=args.resume)
    return 0


if __name__ == "__main__":
    sys.exit(main())
