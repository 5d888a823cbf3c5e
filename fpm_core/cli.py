"""The ``fpmflow`` command: run cases, print presets, validate, benchmark, serve."""

from __future__ import annotations

import argparse
import json
import os
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from pydantic import ValidationError

from . import __version__
from .presets import PRESETS, preset, preset_names, preset_parameters
from .spec import CaseSpec


def _parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _assignments(items: list[str]) -> dict[str, object]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"expected key=value, got {item!r}")
        out[key] = _parse_value(value)
    return out


def _set_path(tree: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    node = tree
    for k in keys[:-1]:
        nxt = node[int(k)] if isinstance(node, list) else node.get(k)
        if not isinstance(nxt, (dict, list)):
            raise ValueError(f"--set {dotted}: {k!r} is not a section of the spec")
        node = nxt
    last = keys[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


def load_case(source: str, settings: list[str]) -> CaseSpec:
    """A spec from a JSON file or a preset name, with ``key=value`` overrides.

    For a preset, bare keys that are preset parameters (``re``, ``resolution``…) go to the
    preset; dotted keys (``time.t_end``) and top-level spec fields (``name``) set fields of
    the resulting spec. Any other bare key is an error listing the preset's parameters.
    """
    values = _assignments(settings)
    if source in PRESETS:
        names = preset_parameters(source)
        params = {k: v for k, v in values.items()
                  if k in names or ("." not in k and k not in CaseSpec.model_fields)}
        tree = preset(source, **params).model_dump(mode="json")  # an unknown key: ValueError naming the preset's keys
        values = {k: v for k, v in values.items() if k not in params}
    else:
        path = Path(source)
        if not path.is_file():
            raise ValueError(f"{source!r} is neither a spec file nor a preset ({', '.join(preset_names())})")
        tree = json.loads(path.read_text())
    for key, value in values.items():
        _set_path(tree, key, value)
    return CaseSpec.model_validate(tree)


class ProgressBar:
    """One line on stderr: step, simulated time, percentage and ETA (after ``label``, if given)."""

    def __init__(self, stream=None, width=30, label: str = ""):
        self.stream, self.width, self.label = stream or sys.stderr, width, label

    def __call__(self, p) -> None:
        frac = p.step / p.n_steps if p.n_steps else 1.0
        bar = "#" * int(frac * self.width)
        eta = f"{p.eta_s:7.1f} s" if p.eta_s is not None else "      ?"
        self.stream.write(f"\r{self.label}step {p.step:>8}/{p.n_steps}  t = {p.t:.4g}/{p.t_end:.4g} s  "
                          f"[{bar:<{self.width}}] {100 * frac:5.1f}%  ETA {eta}  frames {p.frames}")
        if p.step >= p.n_steps:
            self.stream.write("\n")
        self.stream.flush()


def _cmd_run(args) -> int:
    from .solver import RunError, run

    spec = load_case(args.case, args.set)
    try:
        result = run(spec, args.out, progress=None if args.quiet else ProgressBar(), resume=args.resume)
    except RunError as err:
        print(f"\nrun failed: {err}\nframes written so far are in {args.out}", file=sys.stderr)
        return 2
    print(f"{result.n_frames} frames, t = {result.times[-1]:.6g} s, written to {result.path}")
    return 0


def _cmd_presets(args) -> int:
    for name in preset_names():
        params = ", ".join(f"{k}={v!r}" for k, v in preset_parameters(name).items())
        doc = (PRESETS[name].__doc__ or "").strip().splitlines()[0]
        print(f"{name:<16} {doc}\n{'':<16} params: {params}")
    return 0


def _cmd_preset(args) -> int:
    print(preset(args.name, **_assignments(args.params)).to_json())
    return 0


def _cmd_explain(args) -> int:
    from .plan import compile_plan
    from .solver import case_size

    spec = load_case(args.case, args.set)
    size = case_size(spec)
    d = spec.discretisation
    print(f"{spec.name}: {d.method.upper()}, {d.frame} frame, {size.particles:,} particles, {size.steps:,} steps, "
          f"{size.frames:,} frames of {', '.join(['position', 'velocity', *spec.output.fields])}")
    print(compile_plan(spec).describe())
    if args.profile:
        from .bench import profile_passes

        seconds, total, particles = profile_passes(spec, args.profile)
        scale = 1e9 / (particles * args.profile)
        print(f"\nprofile: {args.profile} steps after a warm-up, {particles:,} particles, "
              f"{total * scale:.0f} ns per particle-step in all")
        for key, s in [*seconds, ("(the rest)", total - sum(s for _, s in seconds))]:
            print(f"  {key:<18} {s * scale:8.1f} ns  {100 * s / total:5.1f} %")
    return 0


def _cmd_validate(args) -> int:
    from .validation import write_report

    def progress(index: int, total: int, label: str):
        return None if args.quiet else ProgressBar(label=f"[{index}/{total}] {label}: ")

    print(f"report written to {write_report(args.out, progress=progress, high_re=args.high_re)}")
    return 0


def _cmd_report(args) -> int:
    from .report import speed_vs_error

    print(f"report written to {speed_vs_error(args.out)}")
    return 0


def _cmd_bench(args) -> int:
    from .bench import bench

    row = bench(args.case, args.method, args.resolution, args.steps, args.threads)
    print(f"{row['case']} {row['method']}: {row['particles']:,} particles, {row['steps']} steps on "
          f"{row['threads']} thread(s): {row['wall_s']:.3f} s = {row['particle_steps_per_s'] / 1e6:.3f} M "
          f"particle-steps/s (set-up {row['setup_s']:.2f} s, warm-up {row['warmup_s']:.2f} s)")
    if args.json:
        print(json.dumps(row))
    return 0


def _cmd_serve(args) -> int:
    from service import serve  # the one place fpm_core reaches the service: starting it

    serve(host=args.host, port=args.port, data_dir=args.data_dir, workers=args.workers, tokens_file=args.tokens,
          insecure_no_auth=args.insecure_no_auth or None, allowed_hosts=args.allowed_hosts, executor=args.executor,
          scheduler=args.scheduler)
    return 0


def _version() -> str:
    try:
        return version("fpmflow")
    except PackageNotFoundError:  # run from a source tree that is not installed
        return __version__


def _add_serve_parser(sub) -> None:
    p = sub.add_parser("serve", help="start the job service (needs the 'service' extra)",
                       description="Start the fpmflow job service (FastAPI + uvicorn, SQLite store, local worker "
                                   "processes) in the foreground; stop it with Ctrl-C. Each option overrides its "
                                   "FPMFLOW_* environment variable; see docs/service.md for every setting.")
    p.add_argument("--host", default=None, help="address to listen on (FPMFLOW_HOST, default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="TCP port, 0 for any free one (FPMFLOW_PORT, default 8000)")
    p.add_argument("--data-dir", type=Path, default=None,
                   help="job store and result files (FPMFLOW_DATA_DIR, default ./fpmflow-data)")
    p.add_argument("--workers", type=int, default=None,
                   help="solver worker processes, 0 to run none (FPMFLOW_WORKERS, default: half the cores)")
    p.add_argument("--tokens", type=Path, default=None, metavar="FILE",
                   help="bearer tokens, a line '<owner> <token> [admin]' each (FPMFLOW_TOKENS_FILE); without it "
                        "the service is open and listens on loopback only")
    p.add_argument("--insecure-no-auth", action="store_true",
                   help="allow a non-loopback --host without a tokens file (FPMFLOW_INSECURE_NO_AUTH)")
    p.add_argument("--allowed-hosts", default=None, metavar="NAMES",
                   help="comma-separated names clients reach the service by, besides loopback and the bind "
                        "address (FPMFLOW_ALLOWED_HOSTS; '*' for any)")
    p.add_argument("--executor", choices=["local", "dask"], default=None,
                   help="local worker processes (FPMFLOW_EXECUTOR, default) or a Dask cluster (needs the 'dask' extra)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="the Dask scheduler, with --executor dask (FPMFLOW_SCHEDULER)")
    p.set_defaults(func=_cmd_serve)


def _add_case_arguments(p) -> None:
    """A case, as ``load_case`` takes it: a spec file or preset, and ``--set`` overrides."""
    p.add_argument("case", help="SPEC.json or a preset name")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="preset parameter (re=0.1) or spec field (time.t_end=0.1); repeatable")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="fpmflow", description="Finite Particle Method flow solver")
    ap.add_argument("--version", action="version", version=f"fpmflow {_version()}")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run a case (spec file or preset) and write results",
                       description="Run a case, a spec file or a preset (fpmflow presets lists them), writing "
                                   "results.vtkhdf, and results.pvd with frames/*.vtu unless output.vtu is false, "
                                   "into --out (docs/output.md).")
    _add_case_arguments(p)
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--resume", action="store_true",
                   help="continue from the checkpoint in --out (same case; time.t_end may be raised)")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("presets", help="list the presets and their parameters",
                       description="List the presets (the paper's cases) with their parameters and defaults.")
    p.set_defaults(func=_cmd_presets)

    p = sub.add_parser("preset", help="print a preset's spec as JSON",
                       description="Print the complete spec of a preset as JSON, to edit and run with fpmflow run.")
    p.add_argument("name", choices=preset_names(), help="the preset")
    p.add_argument("params", nargs="*", metavar="KEY=VALUE", help="preset parameters (re=0.1 resolution=20)")
    p.set_defaults(func=_cmd_preset)

    p = sub.add_parser("explain", help="print what a case computes each step (its plan of passes)",
                       description="Print the passes a case's spec compiles into, in the order a step runs them: "
                                   "what each computes, after which equation, and which terms share a pair loop. "
                                   "A term the spec does not declare has no pass.")
    _add_case_arguments(p)
    p.add_argument("--profile", type=int, default=0, metavar="STEPS",
                   help="also run STEPS steps (after one warm-up step) and print each pass's time per particle-step")
    p.set_defaults(func=_cmd_explain)

    p = sub.add_parser("validate", help="run the paper's validation cases, write a Markdown report with plots",
                       description="Run the paper's cases (Figs. 3-7 and 9, Table 1: channel flows, the cavity, "
                                   "the Lagrangian cavity at Re 100 (32²), "
                                   "the dam break) and write summary.md, errors.json and the figures into --out, "
                                   "each run's files under --out/runs/. Takes about 8 CPU-minutes and writes "
                                   "about 170 MB.")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--high-re", action="store_true",
                   help="also the cavity at Re 400 (64²) and 1000 (100²) against Ghia et al. (1982): about 10 "
                        "CPU-minutes more")
    p.set_defaults(func=_cmd_validate)

    p = sub.add_parser("report", help="reports: speed-vs-error (every method x resolution against references)",
                       description="speed-vs-error: Poiseuille, Couette and the cavity with every scheme at 10-80 "
                                   "particles across, against the references; writes summary.md, results.csv and "
                                   "pareto.png into --out (each run's files under --out/runs/), printing a line "
                                   "per finished run.")
    p.add_argument("kind", choices=["speed-vs-error"], help="the report to write")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("bench", help="time full solver steps of a preset",
                       description="Time --steps full solver steps of a preset after one warm-up step (which "
                                   "compiles or loads the kernels); prints particle-steps per second.")
    p.add_argument("--case", required=True, choices=preset_names(), help="the preset")
    p.add_argument("--method", default="fpm", choices=["fpm", "cspm", "sph"],
                   help="approximation method (default: %(default)s)")
    p.add_argument("--resolution", type=int, required=True, help="the preset's resolution (particles across)")
    p.add_argument("--steps", type=int, default=100, help="timed steps (default: %(default)s)")
    p.add_argument("--threads", type=int, default=None,
                   help="Numba threads (default: NUMBA_NUM_THREADS, else every core)")
    p.add_argument("--json", action="store_true", help="last line: one JSON object")
    p.set_defaults(func=_cmd_bench)

    _add_serve_parser(sub)
    return ap


def describe_validation_error(err: ValidationError) -> str:
    """One line per problem, ``location: message (got input)``, instead of pydantic's report."""
    lines = []
    for e in err.errors():
        where = ".".join(str(p) for p in e["loc"]) or "spec"
        got = f" (got {e['input']!r})" if "input" in e and not isinstance(e["input"], dict) else ""
        lines.append(f"{where}: {e['msg']}{got}")
    return "\n  ".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code = args.func(args)
        sys.stdout.flush()  # here, so that a closed pipe is met inside the try
        return code
    except BrokenPipeError:  # `fpmflow presets | head -1`: stop quietly, like a tool killed by SIGPIPE
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return 141
    except ValidationError as err:
        print(f"fpmflow {args.command}: {describe_validation_error(err)}", file=sys.stderr)
        return 2
    except (ValueError, TypeError) as err:
        print(f"fpmflow {args.command}: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
