"""The Python API for notebooks and scripts (docs/api.md); `import hil` re-exports it lazily (hil/__init__.py).

hil.api.simulation  load_scenario, simulate → SimulationResult
hil.api.campaign    run_campaign → CampaignResult
hil.api.run_folder  open_run → RunFolder (report, scenario, trace, recording, show)
hil.api.tables      the optional pandas extra
"""
