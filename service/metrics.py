"""Prometheus metrics: request latency from this process, job metrics from Redis.

Request latency is a histogram kept in the API process (with ``PROMETHEUS_MULTIPROC_DIR`` set,
prometheus_client aggregates several API processes). Job metrics are not process-local: the
workers write them to Redis (``service.jobs``), and a custom collector reads them at scrape time,
so any API process reports the same numbers: jobs by state, queue depth, job duration, points
processed, live workers.
"""

from __future__ import annotations

import os
import time

from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily
from prometheus_client.multiprocess import MultiProcessCollector

from service.jobs import DURATION_BUCKETS

LATENCY_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60)


class JobCollector:
    """Reads job statistics from Redis at scrape time."""

    def __init__(self, services) -> None:
        self.services = services

    def collect(self):
        svc = self.services
        stats = svc.jobs.stats()
        by_state = GaugeMetricFamily("treeskel_jobs", "Jobs by state", labels=["state"])
        for state, n in stats["by_state"].items():
            by_state.add_metric([state], n)
        yield by_state
        yield GaugeMetricFamily("treeskel_queue_depth", "Job messages waiting in the queue",
                                value=svc.redis.llen(svc.queue.depth_key()))
        d = stats["duration"]
        buckets = [(str(float(b)), int(d.get(f"le:{b}", 0))) for b in DURATION_BUCKETS]
        buckets.append(("+Inf", int(d.get("count", 0))))
        yield HistogramMetricFamily("treeskel_job_duration_seconds", "Duration of succeeded jobs",
                                    buckets=buckets, sum_value=float(d.get("sum", 0)))
        yield CounterMetricFamily("treeskel_points_processed", "Input points of succeeded jobs", value=stats["points"])
        workers = sum(1 for _ in svc.redis.scan_iter(match=svc.settings.key("worker", "*"), count=100))
        yield GaugeMetricFamily("treeskel_workers_alive", "Workers with a fresh heartbeat", value=workers)


class Metrics:
    def __init__(self, services) -> None:
        self.registry = CollectorRegistry(auto_describe=False)
        self.multiprocess = bool(os.environ.get("PROMETHEUS_MULTIPROC_DIR"))
        self.latency = Histogram("treeskel_http_request_duration_seconds", "HTTP request latency",
                                 ["method", "route", "status"], buckets=LATENCY_BUCKETS,
                                 registry=None if self.multiprocess else self.registry)
        self.jobs = JobCollector(services)
        if not self.multiprocess:
            self.registry.register(self.jobs)

    def observe(self, method: str, route: str, status: int, started: float) -> None:
        self.latency.labels(method, route, str(status)).observe(time.perf_counter() - started)

    def render(self) -> tuple[bytes, str]:
        registry = self.registry
        if self.multiprocess:
            registry = CollectorRegistry(auto_describe=False)
            MultiProcessCollector(registry)
            registry.register(self.jobs)
        return generate_latest(registry), CONTENT_TYPE_LATEST
