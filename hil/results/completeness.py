"""Whether a bus run is complete: a run is judged only on what it was planned to run, all of it seen.

    incomplete_reasons(report) -> list[str]     empty for a complete run; otherwise one line per shortfall
    replay_incomplete_reasons(report, rows_in_log) -> list[str]   the same for `replay` of the run's log

A shortfall makes the verdict INCOMPLETE (hil.results.verdict: below FAULT and INTERRUPTED, above FAIL),
never PASS, whatever the criteria say of the ticks that did run:

- ticks run < ticks planned (`ticks`, `ticks_planned`): the run ended early, e.g. on a (forged) STOPPED;
- ticks answered < ticks counted (`ticks_answered`): the controller's clock counted periods it never
  answered (a jump of its SENSORS counter), so "N/N ticks" would overstate what ran;
- telemetry rows lost (`telemetry.<prefix>.rows_dropped`) or a recorder process that ended abnormally
  (`recorder_exit`, `lost_from_t_s`): the recording does not hold the run;
- CAN-log frames lost (`can_log.frames_dropped`, `write_error`): a replay of the log cannot check the run.
"""

from __future__ import annotations

from collections.abc import Mapping


def incomplete_reasons(report: Mapping) -> list[str]:
    """The reasons `report` (a bus run's report.json dict) is not a complete run; empty when it is."""
    reasons = []
    ticks = int(report.get("ticks") or 0)
    planned = report.get("ticks_planned")
    if planned is not None and ticks < planned:
        reasons.append(f"ran {ticks} of {planned} planned ticks")
    answered = report.get("ticks_answered")
    if answered is not None and answered < ticks:
        reasons.append(f"answered {answered} of the {ticks} ticks its clock counted (a SENSORS counter jump)")
    for prefix, stats in sorted((report.get("telemetry") or {}).items()):
        if not isinstance(stats, Mapping):
            continue
        dropped = stats.get("rows_dropped") or 0
        if dropped:
            reasons.append(f"telemetry {prefix}: {dropped} of {stats.get('rows_recorded')} rows lost")
        if stats.get("recorder_exit"):
            since = stats.get("lost_from_t_s")
            reasons.append(f"telemetry {prefix}: the recorder process {stats['recorder_exit']}"
                           + (f" (rows lost from t = {since:.3f} s)" if isinstance(since, (int, float)) else ""))
    log = report.get("can_log")
    if isinstance(log, Mapping) and (log.get("frames_dropped") or log.get("write_error")):
        reasons.append(f"CAN log {log.get('path')}: {log.get('frames_dropped') or 0} frames not logged"
                       + (f" ({log['write_error']})" if log.get("write_error") else ""))
    return reasons


def replay_incomplete_reasons(report: Mapping, rows_in_log: int) -> list[str]:
    """Why a replay of a run's log cannot vouch for the run: the run lost CAN-log frames (its report.json
    beside the log), or the log holds fewer ticks than the run's report counted (the file was cut). A run
    that ended early for its own reasons (a fault) is judged by its own verdict, not here."""
    reasons = [f"the run: {reason}" for reason in incomplete_reasons({"can_log": report.get("can_log")})]
    ticks = report.get("ticks")
    if isinstance(ticks, int) and rows_in_log < ticks:
        reasons.append(f"the log ends early: it holds {rows_in_log} of the run's {ticks} ticks (truncated?)")
    return reasons
