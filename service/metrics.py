"""Prometheus metrics of one worker: requests, observations and latency per planner; the
process (``process_resident_memory_bytes``, ``process_open_fds``, CPU seconds, ...), open sessions,
requests in flight and the bytes of cached planner geometry.

Each app gets its own registry (several apps in one process stay independent). With several
uvicorn workers each worker reports its own numbers; scrape them per worker or aggregate upstream.
"""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, ProcessCollector, generate_latest
from prometheus_client.exposition import CONTENT_TYPE_LATEST

LATENCY_BUCKETS = (0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 1.0, 2.5)

CONTENT_TYPE = CONTENT_TYPE_LATEST


def _layout_cache_bytes() -> float:
    from planners import navigation

    return navigation.cache_bytes()


def _encoder_cache_bytes() -> float:
    from planners.dqn import encoding_geometry

    return encoding_geometry.cache_bytes()


class ServiceMetrics:
    def __init__(self, open_sessions=lambda: 0) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.in_flight = 0  # kept by service.guard.Guard
        ProcessCollector(registry=self.registry)
        Gauge("collector_sim_open_sessions", "sessions open in this worker",
              registry=self.registry).set_function(open_sessions)
        Gauge("collector_sim_requests_in_flight", "HTTP requests being answered by this worker (this one included)",
              registry=self.registry).set_function(lambda: self.in_flight)
        Gauge("collector_sim_layout_cache_bytes", "estimated bytes of per-layout planner geometry cached",
              registry=self.registry).set_function(_layout_cache_bytes)
        Gauge("collector_sim_encoder_cache_bytes", "estimated bytes of the learned planners' per-layout encoder tables cached",
              registry=self.registry).set_function(_encoder_cache_bytes)
        self.requests = Counter(
            "collector_sim_requests",
            "planner requests by endpoint, planner and HTTP status",
            ("endpoint", "planner", "status"),
            registry=self.registry,
        )
        self.observations = Counter(
            "collector_sim_observations",
            "observations decided, by planner",
            ("planner",),
            registry=self.registry,
        )
        self.latency = Histogram(
            "collector_sim_decision_seconds",
            "time from request body to response body (parse, decide, encode), by endpoint and planner",
            ("endpoint", "planner"),
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )
        self.rejected = Counter(
            "collector_sim_rejected",
            "requests refused before reaching a planner endpoint (401 API key, 413 body size, 415 media type, 400)",
            ("status",),
            registry=self.registry,
        )
        self._children: dict[tuple, tuple] = {}

    def record(self, endpoint: str, planner: str, status: int, seconds: float, observations: int) -> None:
        key = (endpoint, planner, status)
        children = self._children.get(key)
        if children is None:
            if len(self._children) > 4096:  # bounded label sets: unknown names share one label
                planner, key = "(other)", (endpoint, "(other)", status)
            children = (
                self.requests.labels(endpoint, planner, str(status)),
                self.latency.labels(endpoint, planner),
                self.observations.labels(planner),
            )
            self._children[key] = children
        req, lat, obs = children
        req.inc()
        lat.observe(seconds)
        if observations:
            obs.inc(observations)

    def reject(self, status: int) -> None:
        self.rejected.labels(str(status)).inc()

    def exposition(self) -> bytes:
        return generate_latest(self.registry)
