"""schemathesis against the running service's own OpenAPI schema: generated requests (valid and
invalid) never get a 5xx, and every response conforms to the documented schema, status codes,
content type and headers."""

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
from service.testing import ServiceProcess

# positive_data_acceptance is left out: a schema-valid observation can still be inconsistent (a
# position outside the grid), which the service rightly rejects with 422.
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance,
          response_headers_conformance, negative_data_rejection]

# The operations, read from the app's schema at collection (no server needed for that).
OPERATIONS = [
    (method.upper(), path)
    for path, item in create_app(ServiceSettings()).openapi()["paths"].items()
    for method in item
]


@pytest.fixture(scope="module")
def api_schema():
    env = {"COLLECTOR_SIM_MAX_SESSIONS": "100000", "COLLECTOR_SIM_PLANNERS": '["greedy", "tsp", "random"]'}
    with ServiceProcess(env=env) as svc:
        yield schemathesis.openapi.from_url(svc.url + "/openapi.json")


def test_every_operation_is_covered():
    assert {"/v1/next-move", "/v1/next-moves", "/v1/planners", "/healthz", "/readyz", "/metrics",
            "/v1/sessions"} <= {p for _, p in OPERATIONS}


@pytest.mark.parametrize("mode", [GenerationMode.POSITIVE, GenerationMode.NEGATIVE], ids=["valid", "invalid"])
@pytest.mark.parametrize("method,path", OPERATIONS, ids=[f"{m} {p}" for m, p in OPERATIONS])
def test_no_server_errors_and_responses_conform(api_schema, method, path, mode):
    operation = api_schema[path][method]
    if mode is GenerationMode.NEGATIVE and not operation.body:
        pytest.skip("nothing to make invalid: no body (any string is a valid path parameter)")
    strategy = operation.as_strategy(generation_mode=mode)
    examples = 25 if operation.body else 5

    @hypothesis.given(data=st.data())
    @hypothesis.settings(max_examples=examples, deadline=None, derandomize=True, database=None,
                         suppress_health_check=list(hypothesis.HealthCheck))
    def check(data):
        case = data.draw(strategy)
        case.call_and_validate(checks=CHECKS)

    check()
