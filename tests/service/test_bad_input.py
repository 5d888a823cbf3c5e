"""Bad input never gets a 5xx and never creates a job: a clear RFC 9457 problem instead.

The service under test has no workers (nothing could run anyway) and small limits, and
every rejection is checked to leave the job count unchanged.
"""

from __future__ import annotations

import copy
import json

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from .conftest import Server

LIMITS = {"FPMFLOW_MAX_PARTICLES": "5000", "FPMFLOW_MAX_STEPS": "100000", "FPMFLOW_MAX_FRAMES": "500",
          "FPMFLOW_MAX_BODY_BYTES": "65536", "FPMFLOW_MAX_PARTICLE_STEPS": "1000000",
          "FPMFLOW_MAX_OUTPUT_BYTES": "5000000"}


@pytest.fixture(scope="module")
def srv(tmp_path_factory, warm_numba):
    s = Server(tmp_path_factory.mktemp("badinput") / "data", workers=0, env=LIMITS).start()
    yield s
    s.stop()


@pytest.fixture(scope="module")
def case(srv) -> dict:
    r = srv.client.get("/v1/presets/poiseuille", params={"resolution": 10, "t_end": 0.002})
    assert r.status_code == 200, r.text
    return r.json()


def n_jobs(srv: Server) -> int:
    return sum(srv.client.get("/healthz").json()["jobs"].values())


def problem(r: httpx.Response, status: int) -> dict:
    assert r.status_code == status, (r.status_code, r.text)
    assert r.headers["content-type"].startswith("application/problem+json"), r.headers
    body = r.json()
    assert body["status"] == status and body["title"] and body["type"].startswith("/problems/"), body
    assert body.get("detail"), body
    return body


def post_raw(srv: Server, content: bytes | str, status: int, ctype: str = "application/json", **kw) -> dict:
    before = n_jobs(srv)
    r = srv.client.post("/v1/jobs", content=content, headers={"content-type": ctype, **kw.pop("headers", {})}, **kw)
    body = problem(r, status)
    assert n_jobs(srv) == before, "a rejected request created a job"
    return body


def post(srv: Server, doc, status: int, **kw) -> dict:
    return post_raw(srv, json.dumps(doc), status, **kw)


def paths(body: dict) -> list[str]:
    assert body.get("errors"), body
    for e in body["errors"]:
        assert e["path"] and e["pointer"].startswith("#") and e["message"], e
    return [e["path"] for e in body["errors"]]


def with_(case: dict, dotted: str, value) -> dict:
    doc = copy.deepcopy(case)
    node = doc
    *head, last = [int(p) if p.isdigit() else p for p in dotted.split(".")]
    for p in head:
        node = node[p]
    node[last] = value
    return {"case": doc}


@pytest.mark.parametrize("content", [
    '{"preset": "poiseuille",',  # truncated
    "{'preset': 'poiseuille'}",  # not JSON quotes
    "",  # empty
    b"\xff\xfe{}",  # not UTF-8
    "[" * 5000 + "]" * 5000,  # nested too deeply for comfort (or: not an object)
])
def test_malformed_json_is_400_or_422(srv, content):
    r = srv.client.post("/v1/jobs", content=content, headers={"content-type": "application/json"})
    assert r.status_code in (400, 422), r.text
    problem(r, r.status_code)


def test_malformed_json_says_where(srv):
    body = post_raw(srv, '{"preset": "poiseuille", "params": {"re": }}', 400)
    assert body["type"] == "/problems/malformed-json"
    assert "line 1 column" in body["detail"]


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_literals_are_not_json(srv, literal):
    body = post_raw(srv, '{"preset": "poiseuille", "params": {"re": %s}}' % literal, 400)
    assert "finite" in body["detail"] or "NaN" in body["detail"]


def test_non_finite_inside_a_case(srv, case):
    text = json.dumps({"case": case}).replace('"t_end": 0.002', '"t_end": NaN')
    assert "NaN" in text
    post_raw(srv, text, 400)


BIG = "1" + "0" * 400  # the audit's 401-digit integer (issue 10)


@pytest.mark.parametrize("literal, where", [
    ("1e999", "params.re"), ("-1e400", "params.re"), (BIG, "params.re"), (BIG, "params.resolution"),
    ("-" + BIG, "params.t_end"), ("9" * 6000, "params.resolution"), (str(2**63), "params.resolution"),
])
def test_numbers_out_of_range_name_their_field(srv, literal, where):
    """Issue 10: a number that overflows a float, or an integer beyond 64 bits, is a 422 naming
    the field (it was a 500 that reset the connection, or a 400 naming nothing)."""
    body = post_raw(srv, '{"preset": "poiseuille", "params": {"%s": %s}}' % (where.split(".")[1], literal), 422)
    assert paths(body) == [where], body
    assert body["errors"][0]["type"] == "number_out_of_range"


@pytest.mark.parametrize("field", ["wall_force.strength", "time.t_end", "geometry.fluid.0.seed",
                                   "geometry.fluid.0.counts.0", "geometry.walls.1.velocity.0"])
def test_huge_integers_in_a_case_name_their_field(srv, case, field):
    """The audit's 401-digit ``wall_force.strength`` was accepted and stored as null."""
    marker = 123456789.25
    text = json.dumps(with_(case, field, marker)).replace(repr(marker), BIG)
    assert paths(post_raw(srv, text, 422)) == ["case." + field]


@pytest.mark.parametrize("preset, params, where", [
    ("poiseuille", {"re": 1e200}, "params.re"),
    ("poiseuille", {"re": 1e308}, "params.re"),
    ("couette", {"re": 1e308}, "params.re"),
    ("cavity", {"re": 1e308}, "params.re"),
    ("dam_break", {"sound_speed_factor": 0}, "params.sound_speed_factor"),
    ("dam_break", {"height": 0}, "params.height"),
    ("dam_break", {"height": 1e308}, "params.height"),
    ("dam_break", {"height": 1e308, "resolution": 20}, "params.height"),  # the one that fails on its own
    ("poiseuille", {"t_end": 1e308}, "params.t_end"),  # the step count overflows when sized
])
def test_preset_values_whose_case_overflows_are_named(srv, preset, params, where):
    """Issue 10: each was a 500 (OverflowError / ZeroDivisionError in the preset, or an inf that
    pydantic let through); a follow-up request on the same keep-alive connection must work."""
    body = post(srv, {"preset": preset, "params": params}, 422)
    assert paths(body) == [where], body
    assert srv.client.get("/healthz").status_code == 200


def test_a_case_whose_step_count_overflows_names_its_time(srv, case):
    body = post(srv, with_(case, "time.t_end", 1e308), 422)  # t_end / dt = inf
    assert paths(body) == ["case.time"] and "cannot size" in body["detail"], body


@pytest.mark.parametrize("query, where", [
    ("t_end=Infinity", "query.t_end"), ("t_end=1e400", "query.t_end"), ("re=1e308", "query.re"),
    (f"resolution={BIG}", "query.resolution"),
])
def test_preset_query_out_of_range_is_422(srv, query, where):
    """``GET /v1/presets/poiseuille?t_end=Infinity`` answered 200 with ``"t_end": null``."""
    body = problem(srv.client.get(f"/v1/presets/poiseuille?{query}"), 422)
    assert paths(body) == [where], body


def test_preset_query_wrong_value_names_the_parameter(srv):
    body = problem(srv.client.get("/v1/presets/poiseuille?resolution=5"), 422)
    assert paths(body) == ["query.resolution"], body


@pytest.mark.parametrize("doc, where", [
    ([], "(body)"),
    ("poiseuille", "(body)"),
    ({"preset": 5}, "preset"),
    ({"preset": "poiseuille", "params": [1, 2]}, "params"),
])
def test_wrong_types_at_the_top(srv, doc, where):
    body = post(srv, doc, 422)
    assert where in paths(body)


@pytest.mark.parametrize("field, value, where", [
    ("time.t_end", "0.5", "case.time.t_end"),  # a string is not a number (strict)
    ("geometry.fluid.0.counts", [True, 4], "case.geometry.fluid.0.counts.0"),
    ("geometry.fluid.0.counts", [2.5, 4], "case.geometry.fluid.0.counts.0"),
    ("fluid", "water", "case.fluid"),
    ("output.vtu", "yes", "case.output.vtu"),
])
def test_wrong_types_in_a_case(srv, case, field, value, where):
    assert where in paths(post(srv, with_(case, field, value), 422))


@pytest.mark.parametrize("field, value, where", [
    ("geometry.fluid.0.size", [0.0, 0.001], "case.geometry.fluid.0.size.0"),
    ("geometry.fluid.0.size", [-0.0005, 0.001], "case.geometry.fluid.0.size.0"),
    ("geometry.fluid.0.counts", [0, 4], "case.geometry.fluid.0.counts.0"),
    ("geometry.fluid.0.counts", [-2, 4], "case.geometry.fluid.0.counts.0"),
    ("time.t_end", 0, "case.time.t_end"),
    ("time.t_end", -1.0, "case.time.t_end"),
    ("time.dt", -1e-4, "case.time.dt"),
    ("fluid.rho0", 0, "case.fluid.rho0"),
    ("output.every", 0, "case.output.every"),
    ("geometry.walls.0.count", 0, "case.geometry.walls.0.count"),
])
def test_zero_or_negative_sizes(srv, case, field, value, where):
    body = post(srv, with_(case, field, value), 422)
    assert body["type"] == "/problems/validation-error"
    assert where in paths(body), body


def test_union_errors_name_the_real_path(srv, case):
    body = post(srv, with_(case, "eos.sound_speed", -1), 422)
    assert set(paths(body)) == {"case.eos.sound_speed"}, body


@pytest.mark.parametrize("doc, where", [
    ({"preset": "poiseuille", "colour": "red"}, "colour"),
    ({"preset": "poiseuille", "params": {"resolution": 10, "viscosity": 1}}, "params.viscosity"),
])
def test_unknown_fields(srv, doc, where):
    assert where in paths(post(srv, doc, 422))


def test_unknown_field_deep_in_a_case(srv, case):
    doc = with_(case, "fluid.viscosity", 1e-6)
    assert "case.fluid.viscosity" in paths(post(srv, doc, 422))


@pytest.mark.parametrize("doc, where", [
    ({}, "(body)"),
    ({"preset": "poiseuille", "case": {}}, "case"),
    ({"preset": "no-such-case"}, "preset"),
    ({"preset": "poiseuille", "params": {"resolution": -2}}, "params"),
    ({"preset": "poiseuille", "params": {"resolution": 5}}, "params"),  # odd: the preset refuses it
])
def test_bad_request_shape_and_preset_params(srv, doc, where):
    body = post(srv, doc, 422)
    assert any(p.startswith(where) for p in paths(body)), body


def test_preset_parameter_of_the_wrong_type_is_named(srv):
    body = post(srv, {"preset": "poiseuille", "params": {"re": "fast"}}, 422)
    assert "re: Input should be a valid number" in body["detail"], body


def test_missing_case_fields(srv, case):
    doc = copy.deepcopy(case)
    del doc["time"]
    assert "case.time" in paths(post(srv, {"case": doc}, 422))


@pytest.mark.parametrize("params, limit", [
    ({"resolution": 200}, "FPMFLOW_MAX_PARTICLES"),  # 200 x 100 fluid particles
    ({"resolution": 10, "t_end": 100.0}, "FPMFLOW_MAX_STEPS"),
    ({"resolution": 20, "t_end": 4.0}, "FPMFLOW_MAX_PARTICLE_STEPS"),  # 240 particles x 40 000 steps
    ({"resolution": 40, "t_end": 1.0}, "FPMFLOW_MAX_OUTPUT_BYTES"),  # 101 frames x 480 particles x 176 B
])
def test_over_the_limits_preset(srv, params, limit):
    body = post(srv, {"preset": "poiseuille", "params": params}, 422)
    assert body["type"] == "/problems/limit-exceeded" and limit in body["detail"], body
    assert paths(body)


def web_rss_kib(srv: Server) -> int:
    status = open(f"/proc/{srv.proc.pid}/status").read()
    return int(status.split("VmRSS:")[1].split()[0])


@pytest.mark.parametrize("route", ["POST /v1/jobs", "GET /v1/presets"])
@pytest.mark.parametrize("params", [{"h_over_dx": 1e300}, {"h_over_dx": 1e5}, {"resolution": 10**12},
                                    {"height": 1e308}, {"sound_speed_factor": 0}, {"t_end": "Infinity"}])
def test_preset_parameters_are_bounded_before_anything_is_built(srv, route, params):
    """The audit's dam break with h/dx = 1e300 grew the web process to 23.6 GB (one wall row
    per h): every preset parameter is now checked against its bounds first — a 422 naming it,
    at once, with the web process's memory unchanged."""
    import time

    before = web_rss_kib(srv)
    t0 = time.monotonic()
    if route == "POST /v1/jobs":
        body = post(srv, {"preset": "dam_break", "params": params}, 422)
    else:
        body = problem(srv.client.get("/v1/presets/dam_break", params=params), 422)
    assert time.monotonic() - t0 < 1.0
    (key,) = params
    assert key in body["detail"], body
    assert web_rss_kib(srv) - before < 20 * 1024, "the web process grew by more than 20 MiB"


@pytest.mark.parametrize("params", [{"resolution": "20"}, {"resolution": 20.0}, {"re": "0.1"}, {"method": 1}])
def test_preset_parameters_are_not_coerced(srv, params):
    """"20" is not a resolution: a preset parameter of the wrong JSON type is refused, not read."""
    (key,) = params
    body = post(srv, {"preset": "poiseuille", "params": params}, 422)
    assert f"params.{key}:" in body["detail"], body


def test_wall_time_budget(tmp_path, warm_numba):
    """A case estimated (particle-steps x FPMFLOW_COST_PER_PARTICLE_STEP_S) to run longer than
    FPMFLOW_MAX_WALL_ESTIMATE_S is refused before it is queued, and so is such a study."""
    s = Server(tmp_path / "data", workers=0, env={"FPMFLOW_MAX_WALL_ESTIMATE_S": "10",
                                                   "FPMFLOW_COST_PER_PARTICLE_STEP_S": "1e-6"}).start()
    try:
        ok = {"preset": "poiseuille", "params": {"resolution": 10, "t_end": 0.1}}  # 12 x 1000: 0.012 s
        assert s.client.post("/v1/jobs", json=ok).status_code == 202
        long = {"preset": "poiseuille", "params": {"resolution": 40, "t_end": 30.0}}  # 440 x 300 000: 132 s
        body = problem(s.client.post("/v1/jobs", json=long), 422)
        assert "FPMFLOW_MAX_WALL_ESTIMATE_S" in body["detail"] and body["size"]["wall_estimate_s"] > 10, body
        body = problem(s.client.post("/v1/jobs", json={"study": {}}), 422)
        assert "FPMFLOW_MAX_WALL_ESTIMATE_S" in body["detail"], body
    finally:
        s.stop()


def test_over_the_frame_limit_case(srv, case):
    doc = with_(case, "time.t_end", 0.5)  # 5000 steps
    doc["case"]["output"]["every"] = 1  # 5001 frames > 500
    body = post(srv, doc, 422)
    assert "FPMFLOW_MAX_FRAMES" in body["detail"] and "case.output.every" in paths(body), body


def test_absurd_particle_count_case(srv, case):
    dx = case["geometry"]["fluid"][0]["size"][0] / case["geometry"]["fluid"][0]["counts"][0]
    doc = with_(case, "geometry.fluid.0.counts", [10**6, 2 * 10**6])  # 2e12 particles, same spacing
    doc["case"]["geometry"]["fluid"][0]["size"] = [10**6 * dx, 2 * 10**6 * dx]
    body = post(srv, doc, 422)
    assert "FPMFLOW_MAX_PARTICLES" in body["detail"], body


def test_mesh_geometry_is_refused_over_http(srv, case):
    doc = copy.deepcopy(case)
    doc["geometry"]["fluid"] = [{"kind": "mesh", "path": "/etc/passwd"}]
    body = post(srv, {"case": doc}, 422)
    assert "case.geometry.fluid.0.kind" in paths(body)
    assert "mesh" in body["detail"]


def test_oversized_body_with_content_length(srv):
    body = post_raw(srv, json.dumps({"preset": "poiseuille", "pad": "x" * 100_000}), 413)
    assert "65536" in body["detail"]


def test_oversized_chunked_body(srv):
    def chunks():
        yield b'{"preset": "poiseuille", "pad": "'
        for _ in range(40):
            yield b"x" * 4096
        yield b'"}'

    before = n_jobs(srv)
    r = srv.client.post("/v1/jobs", content=chunks(), headers={"content-type": "application/json"})
    problem(r, 413)
    assert n_jobs(srv) == before


@pytest.mark.parametrize("ctype", ["application/x-www-form-urlencoded", "text/plain"])
def test_not_json_content_type(srv, ctype):
    body = post_raw(srv, json.dumps({"preset": "poiseuille"}), 415, ctype=ctype)
    assert "application/json" in body["detail"]


def test_bad_idempotency_key(srv):
    post_raw(srv, json.dumps({"preset": "poiseuille"}), 400, headers={"Idempotency-Key": "k" * 300})


@pytest.mark.parametrize("query, where", [
    ("limit=0", "query.limit"), ("limit=1000", "query.limit"), ("limit=abc", "query.limit"),
    ("after=../../etc", "query.after"), ("after=" + "0" * 32, "query.after"), ("state=done", "query.state"),
])
def test_bad_list_queries(srv, query, where):
    body = problem(srv.client.get(f"/v1/jobs?{query}"), 422)
    assert where in paths(body)


def test_unknown_routes_and_methods_are_problems(srv):
    problem(srv.client.get("/v2/nothing"), 404)
    problem(srv.client.put("/v1/jobs"), 405)
    problem(srv.client.get("/v1/jobs/" + "a" * 32), 404)
    problem(srv.client.get("/v1/jobs/not-a-job-id"), 404)
    problem(srv.client.post("/v1/jobs/" + "a" * 32 + "/cancel", json={}), 404)
    problem(srv.client.delete("/v1/jobs/" + "a" * 32), 404)
    problem(srv.client.get("/v1/presets/nope"), 404)


def test_problem_types_are_documented(srv):
    body = post(srv, {"preset": 5}, 422)
    r = srv.client.get(body["type"])
    assert r.status_code == 200 and r.json()["title"] == body["title"]


# -- fuzzing: mutate a valid case anywhere, never a 5xx ---------------------------------------

def _leaves(node, prefix=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _leaves(v, (*prefix, i))
    yield prefix


JUNK = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**20), 10**20) | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
    max_leaves=6,
)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(data=st.data())
def test_fuzzed_cases_never_5xx(srv, case, data):
    doc = {"case": copy.deepcopy(case)}
    leaves = [p for p in _leaves(doc["case"]) if p]
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(leaves))
        node = doc["case"]
        try:
            for p in path[:-1]:
                node = node[p]
            action = data.draw(st.sampled_from(["replace", "delete", "extra"]))
            if action == "replace":
                node[path[-1]] = data.draw(JUNK)
            elif action == "delete" and isinstance(node, dict):
                del node[path[-1]]
            elif isinstance(node, dict):
                node[data.draw(st.text(min_size=1, max_size=8))] = data.draw(JUNK)
        except (KeyError, IndexError, TypeError):
            continue
    before = n_jobs(srv)
    r = srv.client.post("/v1/jobs", json=doc)
    assert r.status_code < 500, r.text
    if r.status_code == 202:
        assert n_jobs(srv) == before + 1
    else:
        problem(r, r.status_code)
        assert n_jobs(srv) == before


def test_a_bad_initial_field_expression_is_a_422_naming_field_and_token(srv, case):
    body = post(srv, with_(case, "geometry.fluid.0.velocity", ["-100*x", "__import__('os').getcwd()"]), 422)
    assert body["type"] == "/problems/validation-error"
    assert paths(body) == ["case.geometry.fluid.0.velocity.1"], body
    assert "unknown function: '__import__'" in body["detail"], body


def test_an_expression_of_an_unknown_name_is_refused(srv, case):
    body = post(srv, with_(case, "geometry.fluid.0.pressure", "1000*z"), 422)
    assert paths(body) == ["case.geometry.fluid.0.pressure"], body
    assert "'z'" in body["detail"], body
