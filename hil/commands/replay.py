"""`pmsm-bench replay LOG`: open-loop replay of a CAN log against a controller (or, `--plant`, the plant emulator).

The logged SENSORS frames go to the scenario's controller, exactly as the controller node would
take them, and its VOLTAGE answers are compared with the logged ones (hil.engine.replay); with
`--plant` the logged VOLTAGE frames go to the scenario's plant emulator and its SENSORS are
compared.  The scenario (with the run's --set overrides), controller and mode default to the run's own
(report.json beside the log, as `up`/`controller --can-log` leave it, and the scenario text kept beside it in
scenario.toml, so a run folder replays from anywhere); `--scenario`, `--controller` and
`--mode` replace them and `--set KEY=VALUE` changes one key on top, e.g. to check a gain change against
a recorded run: `pmsm-bench replay runs/…/bus.blf --set controller.backstepping.k1=900`.

Exit status: 0 every tick agrees within --tolerance-lsb of the wire's resolution and the log holds the
whole run; 1 they diverge (the first divergent tick is printed), or INCOMPLETE: the run's report.json
says it lost log frames or ticks, or the log holds fewer ticks than the report (a cut file)
(hil.results.completeness.replay_incomplete_reasons; without a report.json a note says that this cannot
be told); 2 bad input (no such log, no scenario, no frames, the node's frames on several channels
without --channel).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hil.commands import options, status
from hil.telemetry.plotting import matplotlib_available, not_drawn, require_matplotlib


def add_replay_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", metavar="LOG", help="CAN log of a bench node (.blf .asc .log .csv .trc .mf4), e.g. runs/…/bus.blf")
    p.add_argument("--plant", action="store_true",
                   help="replay the logged VOLTAGE frames to the plant emulator and compare its SENSORS (default: "
                        "the logged SENSORS to the controller, compare its VOLTAGE)")
    p.add_argument("--scenario", metavar="FILE",
                   help="scenario TOML whose controller (or plant) to replay, e.g. with one gain changed "
                        "(default: the run's, from report.json beside LOG)")
    options.add_set(p)
    options.add_controller(p)
    options.add_mode(p)
    options.add_node_id(p)
    p.add_argument("--channel", type=int, metavar="N",
                   help="replay the frames of channel N only, numbered as python-can's BLF/ASC readers do (0: vcan0, "
                        "can0, Vector's CAN 1); needed for a log holding the node on several channels")
    p.add_argument("--tolerance-lsb", type=float, default=1.0, metavar="N",
                   help="a tick agrees when each value is within N LSB of the wire's resolution (default 1; 0: bit for bit)")
    p.add_argument("--figure", metavar="PATH.png",
                   help="the figure of logged vs replayed values (default: LOG's name with -replay.png)")
    p.add_argument("--no-figure", action="store_true", help="write no figure")
    options.add_json(p, "the comparison")


def _run_report(log: Path) -> dict:
    """report.json of the run folder the log is in ({} when there is none)."""
    path = log.parent / "report.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _run_channel(report: dict) -> int | None:
    """The channel number of the run's CAN log (its report's ``can_log``), None without one: what a CSV log,
    which has no channel column, was logged on."""
    from drivers.canlog import channel_number

    log = report.get("can_log") or {}
    return log.get("channel_number", channel_number(log["channel"]) if "channel" in log else None)


def _settings(args: argparse.Namespace, log: Path):
    """(scenario, controller, mode, where they came from) from the options, else the run's report.json."""
    from hil.config.scenario import load_scenario
    from hil.errors import ConfigError

    from hil.session.outputs import RUN_SCENARIO

    report = _run_report(log)
    kept = log.parent / RUN_SCENARIO
    scenario_path = args.scenario or (str(kept) if report and kept.is_file() else report.get("scenario"))
    if not scenario_path:
        raise ConfigError("--scenario", f"{log}: no report.json beside the log to take the run's scenario from",
                          "pass --scenario FILE")
    source = "--scenario" if args.scenario else f"{log.parent / 'report.json'}"
    run_overrides = {} if args.scenario else dict(report.get("overrides") or {})
    changes = options.overrides(args)
    if changes:
        source += " with --set " + ", ".join(f"{key}={value!r}" for key, value in changes.items())
    scenario = load_scenario(scenario_path, {**run_overrides, **changes})
    controller = args.controller or (None if args.scenario else report.get("controller"))
    if controller:
        scenario = scenario.with_controller(controller)
    mode = args.mode or (None if args.scenario else report.get("mode")) or scenario.run.mode
    return scenario, mode, source


def run_replay(args: argparse.Namespace) -> int:
    from hil.engine.replay import read_can_log, replay_controller, replay_plant
    from hil.errors import ConfigError

    if not (args.tolerance_lsb >= 0.0):
        raise ConfigError("--tolerance-lsb", f"must be ≥ 0, got {args.tolerance_lsb!r}")
    if args.figure and not args.no_figure:
        require_matplotlib("--figure")
    log = Path(args.log)
    frames = read_can_log(log, args.node_id, channel=args.channel, csv_channel=_run_channel(_run_report(log)))
    scenario, mode, source = _settings(args, log)
    if args.plant:
        result = replay_plant(frames, scenario, node_id=args.node_id, mode=mode, tolerance_lsb=args.tolerance_lsb)
        what = f"plant emulator of {scenario.path} ({mode})"
    else:
        result = replay_controller(frames, scenario, node_id=args.node_id, tolerance_lsb=args.tolerance_lsb)
        what = f"controller {scenario.run.controller} of {scenario.path}"
    from hil.results.completeness import replay_incomplete_reasons

    summary = result.summary()
    summary.update(log=str(log), channel=frames[0].channel, scenario=scenario.path, settings_from=source, figure=None)
    if not args.plant:
        from hil.config.controllers import controller_info

        name = scenario.run.controller
        summary["controller_info"] = controller_info(name, scenario.gains[name])
    report = _run_report(log)
    summary["incomplete"] = replay_incomplete_reasons(report, summary["rows"]) if report else []
    if not report:
        summary["notes"] = [*summary["notes"], "no report.json beside the log: whether it holds the whole run "
                                               "cannot be told"]
    if not args.no_figure and matplotlib_available():
        summary["figure"] = str(_figure(args, log, result, what))
    elif not args.no_figure:
        summary["notes"] = [*summary["notes"], not_drawn("the replay figure")]
    if args.json:
        print(json.dumps(summary))
    else:
        print(describe(summary, what))
    return status.PASSED if result.agree and not summary["incomplete"] else status.FAILED


def _figure(args: argparse.Namespace, log: Path, result, what: str) -> Path:
    from hil.telemetry.replay_figure import write_replay_figure

    path = Path(args.figure) if args.figure else log.with_name(f"{log.stem}-replay{'-plant' if args.plant else ''}.png")
    first = result.first_divergent_row
    verdict = "agree" if first is None else f"diverge from tick {int(result.tick[first])}"
    return write_replay_figure(path, title=f"replay of {log.name}: {what} — {verdict}", signals=result.signals,
                               units=result.units, lsb=result.lsb, t_s=result.t_s, logged=result.logged,
                               replayed=result.replayed,
                               first_divergent_t_s=None if first is None else float(result.t_s[first]))


def describe(summary: dict, what: str) -> str:
    """The human-readable verdict: what was replayed, max |Δ| per signal, agreement or the first divergent tick."""
    channel = "" if summary.get("channel") is None else f" (channel {summary['channel']})"
    lines = [f"replay of {summary['log']}{channel}: {what} (settings from {summary['settings_from']}), "
             f"{summary['rows_compared']} of {summary['rows']} ticks compared"]
    for name, delta in summary["max_abs_delta"].items():
        unit, lsb = summary["units"][name], summary["lsb"][name]
        lines.append(f"  {name:8s} max |Δ| {delta:.6g} {unit} ({delta / lsb:.3g} LSB of {lsb:.6g} {unit})")
    first = summary["first_divergent"]
    if first is None and summary.get("incomplete"):
        lines.append("  INCOMPLETE: the ticks compared agree, but the log does not vouch for the run:")
        lines.extend(f"    {reason}" for reason in summary["incomplete"])
    elif first is None:
        exact = "bit for bit" if summary["bit_exact"] else f"within {summary['tolerance_lsb']:g} LSB"
        lines.append(f"  AGREE: every tick {exact}")
    else:
        values = ", ".join(f"{name} logged {first[f'{name}_logged']:.6g} / replayed {first[f'{name}_replayed']:.6g}"
                           for name in summary["max_abs_delta"])
        lines.append(f"  DIVERGED at tick {first['tick']} (t = {first['t_s']:.4f} s): {values}")
    lines.extend(f"  note: {note}" for note in summary["notes"])
    if summary["figure"]:
        lines.append(f"  figure: {summary['figure']}")
    return "\n".join(lines)
