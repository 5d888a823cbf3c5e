"""From a request body to a validated, size-checked :class:`fpm_core.CaseSpec` (or, for a
study job, a :class:`fpm_core.report.StudySpec`).

Nothing here runs a solver: ``fpm_core.case_size`` is a cheap count. Every rejection is a
:class:`~service.problems.ProblemError` (4xx) raised before a job record exists.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any, Callable

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

import fpm_core
from fpm_core.output import bytes_per_particle_frame
from fpm_core.report import StudySpec, resolution_field, study_size

from .problems import ProblemError, field_error, pydantic_errors
from .settings import Settings


class JobCreate(BaseModel):
    """Body of ``POST /v1/jobs``: a full case, a preset name with its parameters, or a
    speed-vs-error study (every case × method × resolution, with a report)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"oneOf": [
        {"required": [key], "properties": {key: {"not": {"type": "null"}},
                                           **({} if key == "preset" else {"params": {"type": "null"}})}}
        for key in ("case", "preset", "study")]})  # the schema of _one_of: {} or two of them are invalid

    case: fpm_core.CaseSpec | None = Field(None, description="a complete case specification")
    preset: str | None = Field(None, min_length=1, max_length=64, description="a preset name, see GET /v1/presets")
    params: dict[str, Any] | None = Field(None, description="keyword parameters of the preset, e.g. {\"re\": 0.1}")
    study: StudySpec | None = Field(None, description="a speed-vs-error study: results.csv, summary.md, pareto.png")

    @model_validator(mode="after")
    def _one_of(self) -> "JobCreate":
        if sum(x is not None for x in (self.case, self.preset, self.study)) != 1:
            raise ValueError('give exactly one of "case", "preset" or "study"')
        if self.params is not None and self.preset is None:
            raise ValueError('"params" goes with "preset"')
        return self


@dataclass(frozen=True)
class ResolvedCase:
    spec: Any  # fpm_core.CaseSpec, or fpm_core.report.StudySpec for kind "study"
    source: dict[str, Any]
    particles: int  # a study: of its largest run
    steps: int  # a study: its number of runs (the job's n_steps)
    frames: int | None
    request_hash: str
    kind: str = "case"
    name: str = ""
    t_end: float | None = None


INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


class _NonFinite(ValueError):
    pass


@dataclass(frozen=True)
class _OutOfRange:
    """A JSON number that does not fit a 64-bit integer or a finite float, kept as its text so
    that the error can name its field."""

    text: str


def _reject_constant(name: str) -> Any:
    raise _NonFinite(name)


def _int64(text: str) -> int | _OutOfRange:
    if len(text.lstrip("-")) > 19:  # before int(): it refuses literals beyond 4300 digits
        return _OutOfRange(text)
    value = int(text)
    return value if INT64_MIN <= value <= INT64_MAX else _OutOfRange(text)


def _finite_float(text: str) -> float | _OutOfRange:
    value = float(text)
    return value if math.isfinite(value) else _OutOfRange(text)


def _out_of_range(document: Any) -> list[tuple[list[str | int], str]]:
    """(path, literal) of every out-of-range number in a parsed document (iterative: no depth limit)."""
    found, stack = [], [([], document)]
    while stack:
        path, node = stack.pop()
        if isinstance(node, _OutOfRange):
            found.append((path, node.text))
        elif isinstance(node, dict):
            stack.extend(([*path, k], v) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend(([*path, i], v) for i, v in enumerate(node))
    return sorted(found, key=lambda item: [str(p) for p in item[0]])


def _out_of_range_message(text: str) -> str:
    shown = text if len(text) <= 24 else f"{text[:12]}...{text[-6:]} ({len(text)} characters)"
    if any(c in text for c in ".eE"):
        return f"{shown} is outside the range of a 64-bit float (|x| < 1.8e308)"
    return f"{shown} does not fit a 64-bit integer ({INT64_MIN} to {INT64_MAX})"


def parse_json(body: bytes, where: list[str | int] = ()) -> Any:
    """Strict JSON: UTF-8, no NaN/Infinity (400: not JSON); a number that overflows a float or an
    integer beyond 64 bits is a 422 naming its field (``where`` + its path in the document)."""
    if not body.strip():
        raise ProblemError(400, "malformed-json", "the request body is empty; send a JSON object")
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProblemError(400, "malformed-json", f"the request body is not UTF-8 ({exc.reason} at byte {exc.start})")
    try:
        document = json.loads(text, parse_constant=_reject_constant, parse_int=_int64, parse_float=_finite_float)
    except _NonFinite as exc:
        raise ProblemError(400, "malformed-json",
                           f"{exc.args[0]!r} is not a finite number; JSON has no NaN or Infinity")
    except json.JSONDecodeError as exc:
        raise ProblemError(400, "malformed-json", f"invalid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}")
    except RecursionError:
        raise ProblemError(400, "malformed-json", "invalid JSON: nested too deeply")
    bad = _out_of_range(document)
    if bad:
        raise _validation_problem([field_error([*where, *path], _out_of_range_message(literal), "number_out_of_range")
                                   for path, literal in bad])
    return document


def request_hash(document: Any) -> str:
    canonical = json.dumps(document, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(canonical.encode()).hexdigest()


def _validation_problem(errors: list[dict[str, Any]], detail: str | None = None) -> ProblemError:
    if detail is None:
        n = len(errors)
        detail = f"{n} invalid field{'s' if n != 1 else ''}: " + "; ".join(
            f"{e['path']}: {e['message']}" for e in errors[:5]) + ("; ..." if n > 5 else "")
    return ProblemError(422, "validation-error", detail, errors=errors)


def _mesh_paths(spec: Any) -> list[list[str | int]]:
    return [["geometry", "fluid", i, "kind"] for i, block in enumerate(spec.geometry.fluid)
            if getattr(block, "kind", None) == "mesh"]


def resolve(document: Any, settings: Settings) -> ResolvedCase:
    """Validate a parsed ``POST /v1/jobs`` body and check it against the service limits."""
    if not isinstance(document, dict):
        raise _validation_problem([field_error([], f"expected a JSON object, got {_json_type(document)}",
                                               "model_type")])
    try:
        req = JobCreate.model_validate_json(json.dumps(document), strict=True)
    except ValidationError as exc:
        raise _validation_problem(pydantic_errors(exc.errors(include_url=False), document))

    if req.study is not None:
        return _resolve_study(req.study, document, settings)
    if req.case is not None:
        spec, prefix = req.case, ["case"]
        source: dict[str, Any] = {"case": spec.name}
    else:
        name = req.preset
        names = list(fpm_core.preset_names())
        if name not in names:
            raise _validation_problem([field_error(["preset"], f"unknown preset {name!r}; known: {', '.join(names)}",
                                                   "unknown_preset")])
        params = req.params or {}
        spec = build_preset(name, params, ["params"])
        prefix = ["params"]
        source = {"preset": name, "params": params}

    mesh = _mesh_paths(spec)
    if mesh:
        raise _validation_problem([
            field_error([*(["case"] if req.case is not None else ["params"]), *p],
                        "mesh-file geometry is not accepted over HTTP (it would read a file on the server); "
                        "use block geometry", "mesh_not_allowed")
            for p in mesh])

    try:
        size = fpm_core.case_size(spec)
        particles, steps, frames = int(size.particles), int(size.steps), int(size.frames)
    except (ValueError, ArithmeticError) as exc:
        message = f"cannot size this case: {exc}"
        if req.case is not None:  # the counts are ints: what overflows is the step count t_end / dt
            where = ["case", "time"] if isinstance(exc, ArithmeticError) else ["case"]
            raise _validation_problem([field_error(where, message, "value_error")])
        raise _validation_problem(_blame(params, ["params"], message, "value_error",
                                         lambda one: fpm_core.case_size(fpm_core.preset(name, **one))))

    particle_steps = particles * steps
    wall_estimate_s = particle_steps * settings.cost_per_particle_step_s
    output_bytes = frames * particles * bytes_per_particle_frame(spec.output.fields, spec.output.vtu)
    over = []
    is_case = req.case is not None
    for what, value, limit, env, where in (
        ("particle count", particles, settings.max_particles, "FPMFLOW_MAX_PARTICLES", ["geometry"]),
        ("time steps", steps, settings.max_steps, "FPMFLOW_MAX_STEPS", ["time"]),
        ("output frames", frames, settings.max_frames, "FPMFLOW_MAX_FRAMES", ["output", "every"]),
        ("particle-steps (particles x time steps)", particle_steps, settings.max_particle_steps,
         "FPMFLOW_MAX_PARTICLE_STEPS", ["time"]),
        (f"estimated wall time (s, at {settings.cost_per_particle_step_s:g} s a particle-step)",
         round(wall_estimate_s), settings.max_wall_estimate_s, "FPMFLOW_MAX_WALL_ESTIMATE_S", ["time"]),
        ("estimated output size (bytes: frames x particles x fields)", output_bytes, settings.max_output_bytes,
         "FPMFLOW_MAX_OUTPUT_BYTES", ["output"]),
    ):
        if value > limit:
            path = [*prefix, *where] if is_case else prefix
            over.append(field_error(path, f"{what} {value} exceeds this service's limit of {limit} ({env})",
                                    "limit_exceeded"))
    if over:
        raise ProblemError(422, "limit-exceeded", "; ".join(e["message"] for e in over), errors=over,
                           limits={"particles": settings.max_particles, "steps": settings.max_steps,
                                   "frames": settings.max_frames, "particle_steps": settings.max_particle_steps,
                                   "wall_estimate_s": settings.max_wall_estimate_s,
                                   "output_bytes": settings.max_output_bytes},
                           size={"particles": particles, "steps": steps, "frames": frames,
                                 "particle_steps": particle_steps, "wall_estimate_s": wall_estimate_s,
                                 "output_bytes": output_bytes})

    return ResolvedCase(spec=spec, source=source, particles=particles, steps=steps, frames=frames,
                        request_hash=request_hash(document), name=spec.name, t_end=float(spec.time.t_end))


_PRESET_FAILURES = (ValidationError, TypeError, ValueError, KeyError, ArithmeticError)


def build_preset(name: str, params: dict[str, Any], where: list[str | int]) -> Any:
    """``fpm_core.preset(name, **params)``; any failure, a derived quantity that overflows
    included, is a 422 naming ``<where>.<key>`` of the parameter(s) responsible."""
    try:
        return fpm_core.preset(name, **params)
    except _PRESET_FAILURES as exc:
        raise _validation_problem(_preset_errors(name, params, where, exc)) from None


def _preset_errors(name: str, params: dict[str, Any], where: list[str | int], exc: Exception) -> list[dict[str, Any]]:
    def build(one: dict[str, Any]) -> None:
        fpm_core.preset(name, **one)

    if not isinstance(exc, ValidationError):
        if isinstance(exc, ArithmeticError):
            return _blame(params, where, f"out of range for preset {name!r} ({type(exc).__name__}: {exc})",
                          "out_of_range", build)
        return _blame(params, where, str(exc) or type(exc).__name__, "value_error", build)
    errors, derived = [], []
    for e in exc.errors(include_url=False):
        loc = list(e.get("loc", ()))
        if loc and loc[0] in params:  # the parameter itself (or the spec field it is passed to as is)
            errors.append(field_error([*where, *loc], str(e.get("msg")), str(e.get("type", "value_error"))))
        else:
            derived.append(f"{'.'.join(map(str, loc)) or 'case'}: {e.get('msg')}")
    if derived:
        errors += _blame(params, where, "gives an invalid case: " + "; ".join(derived), "value_error", build)
    return errors


def _blame(params: dict[str, Any], where: list[str | int], message: str, type_: str,
           fails_with: Callable[[dict[str, Any]], Any]) -> list[dict[str, Any]]:
    """Errors naming each parameter that fails on its own (the others at their defaults), or
    every given parameter when none does."""
    def fails(key: str) -> bool:
        try:
            fails_with({key: params[key]})
        except _PRESET_FAILURES:
            return True
        return False

    keys = [k for k in params if fails(k)] or list(params)
    if not keys:
        return [field_error(where, message, type_)]
    return [field_error([*where, k], message, type_) for k in keys]


def _resolve_study(study: StudySpec, document: Any, settings: Settings) -> ResolvedCase:
    """Size a study with ``case_size`` on each run's preset and check it against the limits:
    the study's own (runs, particle-steps) and the per-case ones (particles, steps) for every run."""
    try:
        size = study_size(study)
    except (ValueError, OverflowError, ZeroDivisionError, ArithmeticError) as exc:
        raise _validation_problem([field_error(["study"], f"cannot size this study: {exc}", "value_error")])
    over: list[dict[str, Any]] = []
    for what, value, limit, env in (
        ("runs", size.runs, settings.max_study_runs, "FPMFLOW_MAX_STUDY_RUNS"),
        ("particle-steps (sum over the runs of particles x time steps)", size.particle_steps,
         settings.max_study_particle_steps, "FPMFLOW_MAX_STUDY_PARTICLE_STEPS"),
        (f"estimated wall time (s, at {settings.cost_per_particle_step_s:g} s a particle-step)",
         round(size.particle_steps * settings.cost_per_particle_step_s), settings.max_wall_estimate_s,
         "FPMFLOW_MAX_WALL_ESTIMATE_S"),
    ):
        if value > limit:
            over.append(field_error(["study"], f"study {what} {value} exceed this service's limit of {limit} ({env})",
                                    "limit_exceeded"))
    seen: set[tuple[str, int, str]] = set()
    for item in size.items:
        field = resolution_field(item.case)
        index = getattr(study, field).index(item.resolution)
        for what, value, limit, env in (
            ("particle count", item.particles, settings.max_particles, "FPMFLOW_MAX_PARTICLES"),
            ("time steps", item.steps, settings.max_steps, "FPMFLOW_MAX_STEPS"),
        ):
            if value > limit and (field, index, what) not in seen:
                seen.add((field, index, what))
                over.append(field_error(["study", field, index],
                                        f"run {item.label}: {what} {value} exceeds this service's limit of {limit} "
                                        f"({env})", "limit_exceeded"))
    if over:
        raise ProblemError(422, "limit-exceeded", "; ".join(e["message"] for e in over), errors=over,
                           limits={"runs": settings.max_study_runs, "particle_steps": settings.max_study_particle_steps,
                                   "particles": settings.max_particles, "steps": settings.max_steps},
                           size={"runs": size.runs, "particle_steps": size.particle_steps,
                                 "particles": size.particles, "steps": size.steps})
    return ResolvedCase(spec=study, source={"study": study.model_dump(mode="json")}, particles=size.particles,
                        steps=size.runs, frames=None, request_hash=request_hash(document), kind="study",
                        name="study_" + "_".join(study.cases), t_end=max(i.t_end for i in size.items))


def _json_type(value: Any) -> str:
    return {dict: "an object", list: "an array", str: "a string", bool: "a boolean", type(None): "null",
            int: "a number", float: "a number"}.get(type(value), type(value).__name__)
