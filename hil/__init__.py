"""Bench runtime: scheduler, controller node, scenarios, telemetry, the pmsm-bench CLI."""
