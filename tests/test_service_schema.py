"""schemathesis against the running service's own OpenAPI schema: generated requests (valid and
invalid, one operation at a time, then stateful: open a session and follow its links to steps and
the close, with the owner secret) never get a 5xx, and every response conforms to the documented
schema, status codes, content type and headers. Over 1,000 cases in all."""

from __future__ import annotations

import hypothesis
import pytest
import schemathesis
from hypothesis import strategies as st
from schemathesis import GenerationMode
from schemathesis.checks import (
    content_type_conformance,
    negative_data_rejection,
    not_a_server_error,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from service.app import create_app
from service.settings import ServiceSettings
from tests.service_support import shared_svc  # noqa: F401

# The module counts its cases across its tests, so under xdist they all run in one worker.
pytestmark = pytest.mark.xdist_group("service_schema")

# positive_data_acceptance is left out: a schema-valid observation can still be inconsistent (a
# position outside the grid, more layout cells than the service takes), which is rightly a 422.
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance,
          response_headers_conformance, negative_data_rejection]
STATEFUL_CHECKS = [c for c in CHECKS if c is not negative_data_rejection]

# The operations, read from the app's schema at collection (no server needed for that).
OPERATIONS = [
    (method.upper(), path)
    for path, item in create_app(ServiceSettings()).openapi()["paths"].items()
    for method in item
]
CASES: dict[str, int] = {}
# examples per operation and mode: generating batches of observations costs the most
EXAMPLES = {
    ("POST", "/v1/next-move", "positive"): 220, ("POST", "/v1/next-move", "negative"): 200,
    ("POST", "/v1/sessions", "positive"): 150, ("POST", "/v1/sessions", "negative"): 150,
    ("POST", "/v1/next-moves", "positive"): 20, ("POST", "/v1/next-moves", "negative"): 20,
    ("POST", "/v1/sessions/{session_id}/next-move", "positive"): 30,
    ("POST", "/v1/sessions/{session_id}/next-move", "negative"): 30,
    ("DELETE", "/v1/sessions/{session_id}", "positive"): 30,
}


@pytest.fixture(scope="module")
def api_schema(shared_svc):
    return schemathesis.openapi.from_url(shared_svc.url + "/openapi.json")


def test_every_operation_is_covered():
    assert {"/v1/next-move", "/v1/next-moves", "/v1/planners", "/healthz", "/readyz", "/metrics", "/v1/sessions",
            "/v2/health/live", "/v2/health/ready"} <= {p for _, p in OPERATIONS}


@pytest.mark.parametrize("mode", [GenerationMode.POSITIVE, GenerationMode.NEGATIVE], ids=["valid", "invalid"])
@pytest.mark.parametrize("method,path", OPERATIONS, ids=[f"{m} {p}" for m, p in OPERATIONS])
def test_no_server_errors_and_responses_conform(api_schema, method, path, mode):
    operation = api_schema[path][method]
    if mode is GenerationMode.NEGATIVE and not operation.body:
        pytest.skip("nothing to make invalid: no body (any string is a valid path parameter)")
    strategy = operation.as_strategy(generation_mode=mode)
    examples = EXAMPLES.get((method, path, mode.value), 10)
    key = f"{method} {path} {mode.value}"

    @hypothesis.given(data=st.data())
    @hypothesis.settings(max_examples=examples, deadline=None, derandomize=True, database=None,
                         suppress_health_check=list(hypothesis.HealthCheck))
    def check(data):
        case = data.draw(strategy)
        case.call_and_validate(checks=CHECKS)
        CASES[key] = CASES.get(key, 0) + 1

    check()


def test_stateful_sessions_follow_their_links(api_schema):
    steps = []

    class Sessions(api_schema.as_state_machine()):
        def validate_response(self, response, case, additional_checks=None, **kwargs):
            steps.append(case.operation.label)
            case.validate_response(response, checks=STATEFUL_CHECKS, transport_kwargs=kwargs or None)

    schemathesis.generation.stateful.run_state_machine_as_test(Sessions, settings=hypothesis.settings(
        max_examples=25, deadline=None, derandomize=True, database=None, stateful_step_count=6,
        suppress_health_check=list(hypothesis.HealthCheck)))
    CASES["stateful"] = len(steps)
    # links were followed: steps and closes of opened sessions, not only unconnected calls
    assert any("next-move" in s and "sessions" in s for s in steps), sorted(set(steps))


def test_over_a_thousand_cases_ran():
    if len(CASES) < len(OPERATIONS) + 1:
        pytest.skip("only part of this module ran")
    assert sum(CASES.values()) >= 1000, CASES
