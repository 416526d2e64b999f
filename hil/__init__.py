"""Bench runtime: scheduler, controller node, scenarios, telemetry, the pmsm-bench CLI — and a Python API.

The API (docs/api.md), imported when first used so `import hil` stays cheap (no numba, Rerun or pandas):

    hil.load_scenario(scenario, overrides, duration=…)   → hil.config.scenario.Scenario
    hil.simulate(scenario, controller, out=…, duration=…) → SimulationResult (.report, .trace, .to_pandas())
    hil.run_campaign(campaign, out=…, workers=…)          → CampaignResult (.table, .summary, .to_pandas())
    hil.open_run(folder)                                  → RunFolder (.report, .scenario, .trace(), .trace_pandas(),
                                                            .recording(), .show())
"""

import importlib

#: each exported name → the module that defines it
_EXPORTS = {
    "load_scenario": "hil.api.simulation",
    "simulate": "hil.api.simulation",
    "SimulationResult": "hil.api.simulation",
    "run_campaign": "hil.api.campaign",
    "CampaignResult": "hil.api.campaign",
    "open_run": "hil.api.run_folder",
    "RunFolder": "hil.api.run_folder",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'hil' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
