"""The ``fpmflow`` command: run cases, print presets, validate, benchmark, serve."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pydantic import ValidationError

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
            raise SystemExit(f"expected key=value, got {item!r}")
        out[key] = _parse_value(value)
    return out


def _set_path(tree: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    node = tree
    for k in keys[:-1]:
        nxt = node[int(k)] if isinstance(node, list) else node.get(k)
        if not isinstance(nxt, (dict, list)):
            raise SystemExit(f"--set {dotted}: {k!r} is not a section of the spec")
        node = nxt
    last = keys[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


def load_case(source: str, settings: list[str]) -> CaseSpec:
    """A spec from a JSON file or a preset name, with ``key=value`` overrides.

    For a preset, bare keys that are preset parameters (``re``, ``resolution``…) go to the
    preset; dotted keys (``time.t_end``) set fields of the resulting spec.
    """
    values = _assignments(settings)
    if source in PRESETS:
        params = {k: v for k, v in values.items() if k in preset_parameters(source)}
        tree = preset(source, **params).model_dump(mode="json")
        values = {k: v for k, v in values.items() if k not in params}
    else:
        path = Path(source)
        if not path.is_file():
            raise SystemExit(f"{source!r} is neither a spec file nor a preset ({', '.join(preset_names())})")
        tree = json.loads(path.read_text())
    for key, value in values.items():
        _set_path(tree, key, value)
    return CaseSpec.model_validate(tree)


class ProgressBar:
    """One line on stderr: step, simulated time, percentage and ETA."""

    def __init__(self, stream=sys.stderr, width=30):
        self.stream, self.width = stream, width

    def __call__(self, p) -> None:
        frac = p.step / p.n_steps if p.n_steps else 1.0
        bar = "#" * int(frac * self.width)
        eta = f"{p.eta_s:7.1f} s" if p.eta_s is not None else "      ?"
        self.stream.write(f"\rstep {p.step:>8}/{p.n_steps}  t = {p.t:.4g}/{p.t_end:.4g} s  "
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
        print(f"{name:<12} {doc}\n{'':<12} params: {params}")
    return 0


def _cmd_preset(args) -> int:
    print(preset(args.name, **_assignments(args.params)).to_json())
    return 0


def _cmd_validate(args) -> int:
    from .validation import write_report

    print(f"report written to {write_report(args.out)}")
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

    serve(host=args.host, port=args.port, data_dir=args.data_dir, workers=args.workers, executor=args.executor,
          scheduler=args.scheduler)
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="fpmflow", description="Finite Particle Method flow solver")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run a case (spec file or preset) and write results")
    p.add_argument("case", help="SPEC.json or a preset name")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="preset parameter (re=0.1) or spec field (time.t_end=0.1); repeatable")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--resume", action="store_true",
                   help="continue from the checkpoint in --out (same case; time.t_end may be raised)")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("presets", help="list the presets and their parameters")
    p.set_defaults(func=_cmd_presets)

    p = sub.add_parser("preset", help="print a preset's spec as JSON")
    p.add_argument("name", choices=preset_names())
    p.add_argument("params", nargs="*", metavar="KEY=VALUE")
    p.set_defaults(func=_cmd_preset)

    p = sub.add_parser("validate", help="run the paper's validation cases, write a Markdown report with plots")
    p.add_argument("--out", required=True, type=Path)
    p.set_defaults(func=_cmd_validate)

    p = sub.add_parser("report", help="reports: speed-vs-error (every method x resolution against references)")
    p.add_argument("kind", choices=["speed-vs-error"])
    p.add_argument("--out", required=True, type=Path)
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("bench", help="time full solver steps of a preset")
    p.add_argument("--case", required=True, choices=preset_names())
    p.add_argument("--method", default="fpm", choices=["fpm", "cspm", "sph"])
    p.add_argument("--resolution", type=int, required=True)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--json", action="store_true", help="last line: one JSON object")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("serve", help="start the job service (needs the 'service' extra)")
    p.add_argument("--host", default=None)
    p.add_argument("--port", type=int, default=None)
    p.add_argument("--data-dir", type=Path, default=None)
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--executor", choices=["local", "dask"], default=None,
                   help="local worker processes (default) or a Dask cluster (needs the 'dask' extra)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help="the Dask scheduler (--executor dask)")
    p.set_defaults(func=_cmd_serve)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValidationError, ValueError, TypeError) as err:
        print(f"fpmflow {args.command}: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
