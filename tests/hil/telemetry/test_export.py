"""`pmsm-bench export`: the recording as a Parquet or CSV table that reproduces the report's metrics."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest

from hil.commands import status
from hil.commands.main import main
from hil.telemetry import signals as sig
from hil.telemetry.export import TIME_COLUMN, recording_table

CONTROLLER_AND_PLANT = [s.name for s in sig.CONTROLLER + sig.LOOP + sig.BUS + sig.PLANT]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("export") / "run"
    main(["up", "scenarios/speed-step.toml", "--bus", "virtual:export-test", "--rerun", "save", "--no-progress", "--json",
          "--out", str(out), "--duration", "1.0"])
    return out


def _rmse(table, ref: str = "omega_m_ref", measured: str = "omega_m_meas") -> float:
    error = np.asarray(table[ref]) - np.asarray(table[measured])
    return float(np.sqrt(np.mean(error ** 2)))


def test_parquet_holds_every_signal_per_tick_and_reproduces_the_report(run_dir, capsys):
    assert main(["export", str(run_dir), "--json"]) == status.PASSED
    written = json.loads(capsys.readouterr().out)["written"]
    assert written == [str(run_dir / "recording.parquet")]
    table = pq.read_table(written[0])
    report = json.loads((run_dir / "report.json").read_text())
    assert table.column_names[0] == TIME_COLUMN and set(CONTROLLER_AND_PLANT) <= set(table.column_names)
    assert table.num_rows == report["ticks"]
    assert np.allclose(table[TIME_COLUMN].to_numpy(), np.arange(report["ticks"]) * 1e-3)
    assert _rmse(table.to_pydict()) == pytest.approx(report["rmse_speed"], rel=1e-12)
    assert np.max(np.abs(table["u_abs"].to_numpy())) == pytest.approx(report["peak_abs_u"], rel=1e-12)
    metadata = table.schema.metadata
    assert json.loads(metadata[b"pmsm_bench.report"]) == report
    columns = json.loads(metadata[b"pmsm_bench.columns"])
    assert columns["omega_m"] == {"unit": "rad/s", "meaning": sig.signal("omega_m").meaning,
                                  "entity_path": "/speed/omega_m"}
    assert table.schema.field("tau_e").metadata[b"unit"] == "N·m".encode()
    assert "/params/true/R_s" in json.loads(metadata[b"pmsm_bench.static"])
    assert any("RUNNING" in e["text"] for e in json.loads(metadata[b"pmsm_bench.events"])["/events"])


def test_csv_and_its_sidecar_carry_the_same(run_dir, tmp_path, capsys):
    out = tmp_path / "run.csv"
    assert main(["export", str(run_dir / "recording.rrd"), "--format", "csv", "-o", str(out)]) == status.PASSED
    assert "rows" in capsys.readouterr().err
    table = pcsv.read_csv(out)
    report = json.loads((run_dir / "report.json").read_text())
    assert table.num_rows == report["ticks"]
    assert _rmse(table.to_pydict()) == pytest.approx(report["rmse_speed"], rel=1e-12)
    sidecar = json.loads(Path(f"{out}.json").read_text())
    assert sidecar["report"] == report and sidecar["columns"]["i_q_true"]["unit"] == "A"


def test_a_compare_recording_prefixes_each_controller(tmp_path):
    from hil.telemetry.recorder import TelemetryRecorder
    from hil.telemetry.sink import SinkSpec, open_sink

    sink = open_sink(SinkSpec("save", path=tmp_path / "two.rrd"))
    width = len(sig.CONTROLLER + sig.OBSERVER)
    for prefix, value in (("a", 1.0), ("b", 2.0)):
        with TelemetryRecorder(sink.stream, prefix) as rec:
            for k in range(3 if prefix == "a" else 2):
                rec.record_controller(k * 1e-3, (value,) * width)
    sink.close()
    table = recording_table([tmp_path / "two.rrd"])
    assert table.t_s.tolist() == [0.0, 0.001, 0.002]
    assert table.values["a/omega_m"].tolist() == [1.0] * 3
    b = table.values["b/omega_m"]
    assert b[:2].tolist() == [2.0, 2.0] and np.isnan(b[2])  # no sample: NaN (CSV: an empty cell)
    assert "a/-w_1" not in table.values and "a/frames_tx" not in table.values


@pytest.mark.parametrize(("argv", "words"), [
    (["/nonexistent-run"], "no such run folder"),
    (["{tmp}"], "no recording.rrd"),
    (["{tmp}/report.json"], "not a Rerun recording"),
    (["{run}", "-o", "/nonexistent-dir/x.parquet"], "--output"),
])
def test_bad_input_exits_2_naming_it(run_dir, tmp_path, capsys, argv, words):
    (tmp_path / "report.json").write_text("{}")
    argv = [a.format(tmp=tmp_path, run=run_dir) for a in argv]
    assert main(["export", *argv]) == status.BAD_INPUT
    assert words in capsys.readouterr().err


def _samples(table) -> int:
    return sum(int(np.isfinite(v).sum()) for v in table.values.values())


def _flipped(data: bytes, at: int, n: int) -> bytes:
    return data[:at] + bytes(b ^ 0xA5 for b in data[at:at + n]) + data[at + n:]


def _header_at(data: bytes, fraction: float) -> int:
    """The offset of the first message header at or after `fraction` of the file (hil.telemetry.recording's
    framing: a flipped byte there is detectable; one inside an Arrow value buffer is not — RRD has no checksum)."""
    from hil.telemetry.recording import FILE_HEADER_BYTES, _message_ends

    starts = [FILE_HEADER_BYTES, *_message_ends(data)]
    return next(start for start in starts if start >= fraction * len(data))


DAMAGE = {  # issue #20: a damaged recording.rrd made `export` crash (traceback, nothing recovered)
    "cut at 1/3": lambda d: d[: len(d) // 3],
    "cut at 2/3": lambda d: d[: len(d) * 2 // 3],
    "4 KiB flipped at 1/2": lambda d: _flipped(d, len(d) // 2, 4096),
    # the low byte of a message's length: the reader loses the framing there
    "one byte flipped in the message header at 3/5": lambda d: _flipped(d, _header_at(d, 0.6) + 8, 1),
}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_a_damaged_recording_exports_the_rows_before_the_damage_and_names_it(run_dir, tmp_path, capsys, damage):
    whole = (run_dir / "recording.rrd").read_bytes()
    damaged = tmp_path / "recording.rrd"
    damaged.write_bytes(DAMAGE[damage](whole))
    whole_table = recording_table([run_dir / "recording.rrd"])
    code = main(["export", str(damaged), "--json"])
    out, err = capsys.readouterr()
    assert code == status.FAILED, err
    summary = json.loads(out)
    # some samples are gone, some kept: which rows survive depends on how the recorder batched its chunks (one
    # signal's whole series may lie before the cut, so the row count alone can stay full)
    kept = recording_table([damaged])
    assert 0 < summary["rows"] <= whole_table.t_s.size and summary["rows"] == kept.t_s.size
    assert 0.1 * _samples(whole_table) < _samples(kept) < _samples(whole_table)
    (cut,) = summary["cut"]
    offset = int(cut.split("damaged at byte ")[1].split()[0])
    assert str(damaged) in cut and f"of {damaged.stat().st_size}" in cut and "chunks before the damage recovered" in cut
    first_bad = next(i for i, (a, b) in enumerate(zip(whole, damaged.read_bytes())) if a != b) \
        if "flipped" in damage else damaged.stat().st_size
    assert 0 < offset <= first_bad  # the export stops at a message boundary before the damage
    # every sample exported is one of the whole recording, at its time: nothing invented (a sample of the same
    # time stamp that lay after the cut is NaN)
    rows = np.searchsorted(whole_table.t_s, kept.t_s)
    assert np.array_equal(whole_table.t_s[rows], kept.t_s)
    for name, values in kept.values.items():
        values = np.asarray(values)
        finite = np.isfinite(values)
        assert np.array_equal(np.asarray(whole_table.values[name])[rows][finite], values[finite]), name
    assert "damaged recording" in err and f"damaged at byte {offset}" in err
    assert f"exported what came before (up to bench time {float(kept.t_s[-1]):.3f} s)" in err
    assert pq.read_table(summary["written"][0]).num_rows == summary["rows"]


def test_a_recording_without_its_file_header_is_one_line_naming_the_damage(run_dir, tmp_path, capsys):
    whole = (run_dir / "recording.rrd").read_bytes()
    damaged = tmp_path / "recording.rrd"
    damaged.write_bytes(_flipped(whole, 0, 16))
    assert main(["export", str(damaged)]) == status.BAD_INPUT
    err = [line for line in capsys.readouterr().err.splitlines() if "Warning" not in line and line.strip()]
    assert len(err) == 1 and "damaged at byte 0" in err[0] and str(damaged) in err[0]


def test_a_hand_edited_report_is_bad_input_in_one_line(run_dir, tmp_path, capsys):
    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "recording.rrd").write_bytes((run_dir / "recording.rrd").read_bytes())
    (folder / "report.json").write_text('{"verdict": "PASS",')  # cut by an editor
    assert main(["export", str(folder)]) == status.BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "report.json" in err[0] and "is not a readable report" in err[0]
