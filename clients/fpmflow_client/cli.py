"""``fpmflow-client``: submit, follow, cancel and download fpmflow jobs from the shell.

Exit codes: 0 ok; 1 the job failed or was cancelled; 2 bad usage or a request the service
rejected (4xx); 3 the service is unreachable or answered 5xx; 141 the output pipe was closed
(``fpmflow-client list | head``), as for a process that SIGPIPE ends.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

from . import __version__
from .client import DEFAULT_URL, Client, Job
from .errors import ApiError, ConnectionFailed, FpmflowError, JobNotFinished, ServerError, WaitTimeout


def _param(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except ValueError:
        return key, value


def _summary(job: Job) -> str:
    lines = [f"id        {job.id}", f"name      {job.name}", f"state     {job.state}",
             f"progress  {100 * job.progress:.1f}%" + (f"  (step {job.step}/{job.n_steps})" if job.n_steps else ""),
             f"time      {job.t:.6g} / {job.t_end:.6g} s" if job.t_end else None,
             f"frames    {job.frames}",
             f"eta       {job.eta_s:.0f} s" if job.eta_s is not None and job.state == "running" else None,
             f"created   {job.created_at}", f"started   {job.started_at or '-'}",
             f"finished  {job.finished_at or '-'}", f"error     {job.error}" if job.error else None]
    return "\n".join(x for x in lines if x)


def _print_json(obj: Any) -> None:
    print(json.dumps(obj, indent=2))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fpmflow-client", description="Client of the fpmflow job service.")
    p.add_argument("--url", default=os.environ.get("FPMFLOW_URL", DEFAULT_URL),
                   help=f"service URL (env FPMFLOW_URL, default {DEFAULT_URL})")
    p.add_argument("--token", default=None,
                   help="bearer token, for a service started with a tokens file (env FPMFLOW_TOKEN)")
    p.add_argument("--timeout", type=float, default=30.0, help="HTTP timeout per request, s")
    p.add_argument("--version", action="version", version=f"fpmflow-client {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("submit", help="submit a case (SPEC.json) or a preset (PRESET); prints the job id")
    s.add_argument("spec", metavar="SPEC.json|PRESET")
    s.add_argument("-p", "--param", action="append", type=_param, default=[], metavar="KEY=VALUE",
                   help="preset parameter (JSON value), repeatable: -p re=0.1 -p resolution=20")
    s.add_argument("--wait", action="store_true", help="wait for the job, with a progress bar")
    s.add_argument("--download", metavar="DIR", help="after --wait, download the results into DIR")
    s.add_argument("--idempotency-key", help="the same key and body never start a second job")
    s.add_argument("--json", action="store_true", help="print the job as JSON")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    s = sub.add_parser("study", help="submit a speed-vs-error study (case x method x resolution); prints the job id",
                       description="Options left out take the service's defaults (the full study). "
                                   "--resolution sets the resolutions of the chosen channel cases "
                                   "(poiseuille, couette), the cavity and taylor_green alike; --channel-resolution, "
                                   "--cavity-resolution and --vortex-resolution set one list.")
    s.add_argument("--case", dest="cases", action="extend", nargs="+",
                   choices=["poiseuille", "couette", "cavity", "taylor_green"],
                   metavar="CASE", help="poiseuille, couette, cavity, taylor_green (not in the default study; repeatable)")
    s.add_argument("--method", dest="methods", action="extend", nargs="+", choices=["fpm", "fpm-dl", "cspm", "sph"],
                   metavar="METHOD", help="fpm, fpm-dl, cspm, sph (repeatable)")
    s.add_argument("--resolution", dest="resolutions", action="extend", nargs="+", type=int, metavar="N",
                   help="particles across, for every chosen case (repeatable)")
    s.add_argument("--channel-resolution", dest="channel_resolutions", action="extend", nargs="+", type=int,
                   metavar="N", help="particles across the channel (poiseuille, couette; even)")
    s.add_argument("--cavity-resolution", dest="cavity_resolutions", action="extend", nargs="+", type=int,
                   metavar="N", help="particles across the cavity")
    s.add_argument("--vortex-resolution", dest="vortex_resolutions", action="extend", nargs="+", type=int,
                   metavar="N", help="particles along each side of the Taylor-Green square (>= 10)")
    s.add_argument("--wait", action="store_true", help="wait for the job, with a progress bar")
    s.add_argument("--download", metavar="DIR", help="after --wait, download summary.md, results.csv, pareto.png")
    s.add_argument("--idempotency-key", help="the same key and body never start a second job")
    s.add_argument("--json", action="store_true", help="print the job as JSON")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    s = sub.add_parser("status", help="show a job")
    s.add_argument("id")
    s.add_argument("--json", action="store_true")

    s = sub.add_parser("wait", help="wait for a job to end (progress bar)")
    s.add_argument("id")
    s.add_argument("--download", metavar="DIR")
    s.add_argument("--timeout-s", type=float, default=None, help="give up after this many seconds")
    s.add_argument("-q", "--quiet", action="store_true")

    s = sub.add_parser("cancel", help="cancel a job (a running one stops at its next step batch)")
    s.add_argument("id")

    s = sub.add_parser("delete", help="delete a finished job and its files")
    s.add_argument("id")

    s = sub.add_parser("list", help="list jobs, newest first")
    s.add_argument("--limit", type=int, default=20)
    s.add_argument("--after", help="continue after this job id")
    s.add_argument("--state", choices=["queued", "running", "succeeded", "failed", "cancelled"])
    s.add_argument("--all", action="store_true", help="every page")
    s.add_argument("--json", action="store_true")

    s = sub.add_parser("results", help="list a job's downloadable artifacts")
    s.add_argument("id")

    s = sub.add_parser("download", help="download a finished job's results (HDF5 + VTU) into DIR")
    s.add_argument("id")
    s.add_argument("dir")
    s.add_argument("--partial", action="store_true", help="a running job: the VTU frames so far")

    s = sub.add_parser("presets", help="list presets, or print one preset's case as JSON")
    s.add_argument("name", nargs="?")
    s.add_argument("-p", "--param", action="append", type=_param, default=[], metavar="KEY=VALUE")
    return p


def _finish(client: Client, job: Job, download: str | None) -> int:
    print(f"{job.id} {job.state}" + (f": {job.error}" if job.error else ""), file=sys.stderr)
    if download and job.kind == "study":
        if job.done:
            path = client.download(job.id, download)
            print(f"results in {path} (summary.md, results.csv, pareto.png)", file=sys.stderr)
    elif download and job.frames or download and job.succeeded:
        path = client.download(job.id, download)
        print(f"results in {path} (open {path / 'results.pvd'} or results.vtkhdf in ParaView)", file=sys.stderr)
    return 0 if job.succeeded else 1


def study_body(args: argparse.Namespace) -> dict[str, Any]:
    """The StudySpec fields the ``study`` options give (the rest: the service's defaults)."""
    study: dict[str, Any] = {}
    if args.cases:
        study["cases"] = args.cases
    if args.methods:
        study["methods"] = args.methods
    if args.resolutions:
        cases = args.cases or ["poiseuille", "couette", "cavity"]
        if {"poiseuille", "couette"} & set(cases):
            study["channel_resolutions"] = args.resolutions
        if "cavity" in cases:
            study["cavity_resolutions"] = args.resolutions
        if "taylor_green" in cases:
            study["vortex_resolutions"] = args.resolutions
    if args.channel_resolutions:
        study["channel_resolutions"] = args.channel_resolutions
    if args.cavity_resolutions:
        study["cavity_resolutions"] = args.cavity_resolutions
    if args.vortex_resolutions:
        study["vortex_resolutions"] = args.vortex_resolutions
    return study


def run(args: argparse.Namespace) -> int:
    with Client(args.url, token=args.token, timeout=args.timeout) as c:
        if args.command in ("submit", "study"):
            if args.command == "study":
                job = c.submit_study(study_body(args), idempotency_key=args.idempotency_key)
            else:
                job = c.submit(args.spec, dict(args.param) or None, idempotency_key=args.idempotency_key)
            if args.json and not args.wait:
                _print_json(job.raw)
            else:
                print(job.id, flush=True)
            if args.wait or args.download:
                job = c.wait(job.id, progress=not args.quiet)
                if args.json:
                    _print_json(job.raw)
                return _finish(c, job, args.download)
            return 0
        if args.command == "status":
            job = c.get(args.id)
            _print_json(job.raw) if args.json else print(_summary(job))
            return 0
        if args.command == "wait":
            job = c.wait(args.id, progress=not args.quiet, timeout=args.timeout_s)
            return _finish(c, job, args.download)
        if args.command == "cancel":
            job = c.cancel(args.id)
            print(f"{job.id} {job.state}" + (" (cancel requested; stops at its next step batch)"
                                              if job.state == "running" else ""))
            return 0
        if args.command == "delete":
            c.delete(args.id)
            print(f"{args.id} deleted")
            return 0
        if args.command == "list":
            jobs = list(c.iter_jobs(args.state)) if args.all else c.list(args.limit, args.after, args.state).items
            if args.json:
                _print_json([j.raw for j in jobs])
            else:
                print(f"{'ID':32}  {'STATE':9}  {'PROGRESS':>8}  {'CREATED':24}  NAME")
                for j in jobs:
                    print(f"{j.id:32}  {j.state:9}  {100 * j.progress:7.1f}%  {j.created_at or '':24}  {j.name}")
            return 0
        if args.command == "results":
            for a in c.results(args.id):
                size = "-" if a.size is None else str(a.size)
                print(f"{size:>12}  {a.name}{'' if a.ready else '  (being written)'}")
            return 0
        if args.command == "download":
            try:
                path = c.download(args.id, args.dir, partial=args.partial)
            except JobNotFinished as exc:
                raise FpmflowError(f"job {exc.job.id} is {exc.job.state}; wait for it first "
                                   f"(fpmflow-client wait {exc.job.id}), or pass --partial for the frames so far"
                                   ) from None
            print(path)
            return 0
        if args.command == "presets":
            if args.name:
                _print_json(c.preset(args.name, **dict(args.param)))
            else:
                print("\n".join(c.presets()))
            return 0
    raise AssertionError(args.command)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code = run(args)
        sys.stdout.flush()  # here, so that a closed pipe is met inside the try
        return code
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return 141
    except ServerError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3
    except ApiError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ConnectionFailed as exc:
        print(f"error: cannot reach the service: {exc}\nno fpmflow service answers at {args.url}: start one with "
              "`fpmflow serve`, or point --url (or FPMFLOW_URL) at a running one", file=sys.stderr)
        return 3
    except WaitTimeout as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except (FpmflowError, OSError, TypeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
