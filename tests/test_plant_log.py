"""import-log: a plant's BMS log and its map file in, the dataset schema with segments out (through the CLI)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import psychrolib
import pytest

from coolingtower.cli import main
from coolingtower_env.tower import psychrometrics as psy
from coolingtower_env.data.columns import COLUMNS
from coolingtower_env.data.format import load_dataset
from coolingtower_env.plant.log_import import MIN_TRAIN_SEGMENT_MINUTES, import_log

psychrolib.SetUnitSystem(psychrolib.SI)
START = pd.Timestamp("2017-07-03 00:00")
BASE_MAP = """\
[time]
column = "time"
timezone = "UTC"

[site]
pressure_pa = 101325.0

[dry_bulb]
column = "oat"
unit = "°C"

[rel_humidity]
column = "rh"
unit = "%"

[basin_temp]
column = "basin"
unit = "°C"

[fan1]
column = "fan1"
unit = "kW"

[fan2]
column = "fan2"
unit = "kW"

[process_heat]
sum = [{ column = "load", unit = "kW" }]
"""


def base_log(hours: float = 8.0) -> pd.DataFrame:
    """5-minute samples from START: a dry-bulb and a basin ramp, fan 1 stepping from 5 to 8 kW at 02:00."""
    minutes = np.arange(0, hours * 60 + 1, 5)
    return pd.DataFrame({"time": (START + pd.to_timedelta(minutes, unit="min")).strftime("%Y-%m-%d %H:%M:%S"),
                         "oat": 20.0 + 0.01 * minutes, "rh": 50.0, "basin": 25.0 + 0.005 * minutes,
                         "fan1": np.where(minutes < 120, 5.0, 8.0), "fan2": 0.0, "load": 1000.0})


def write(tmp_path: Path, log: pd.DataFrame, map_text: str = BASE_MAP) -> tuple[Path, Path]:
    log_path, map_path = tmp_path / "log.csv", tmp_path / "map.toml"
    log.to_csv(log_path, index=False)
    map_path.write_text(map_text, encoding="utf-8")
    return log_path, map_path


def run_import(tmp_path: Path, log: pd.DataFrame, map_text: str = BASE_MAP, *extra: str) -> pd.DataFrame:
    log_path, map_path = write(tmp_path, log, map_text)
    out = tmp_path / "out" / "plant.parquet"
    assert main(["import-log", str(log_path), "--map", str(map_path), "--out", str(out), *extra]) == 0
    return load_dataset(out)


def minutes_of(frame: pd.DataFrame) -> np.ndarray:
    return ((frame["time"] - START) / pd.Timedelta(minutes=1)).to_numpy()


# -- the minute grid -----------------------------------------------------------------------------

def test_minutes_between_the_samples_fans_held_the_rest_linear(tmp_path, capsys):
    log = base_log()
    # the 02:00 sample, taken 2.5 min late: fan 1 goes to 8 kW there; the ramps are sampled where they are then
    log.loc[24, ["time", "oat", "basin"]] = ["2017-07-03 02:02:30", 20.0 + 0.01 * 122.5, 25.0 + 0.005 * 122.5]
    frame = run_import(tmp_path, log)
    printed = capsys.readouterr().out
    minute = minutes_of(frame)
    # the first sample at 00:00 to the last at 08:00: rows 00:00 .. 07:59 (T_b of the last row is at 08:00)
    assert np.array_equal(minute, np.arange(480)) and set(frame["segment"]) == {0}
    assert list(frame.columns) == [*COLUMNS, "segment"]
    np.testing.assert_allclose(frame["dry_bulb_c"], 20.0 + 0.01 * minute, rtol=0, atol=1e-9)  # at the minute's start
    np.testing.assert_allclose(frame["basin_temp_c"], 25.0 + 0.005 * (minute + 1), rtol=0, atol=1e-9)  # at its end
    assert np.array_equal(frame["basin_temp_noisy_c"], frame["basin_temp_c"])
    # the sample nearest each minute's middle: 01:55 (5 kW) and 02:02:30 (8 kW) meet at 01:58:45, so the minute
    # 01:58 (middle 01:58:30) has 5 kW and 01:59 has 8 kW
    assert np.all(frame["fan1_kw"][minute < 119] == 5.0) and np.all(frame["fan1_kw"][minute >= 119] == 8.0)
    assert np.all(frame["process_heat_w"] == 1e6)
    # the humidity comes through the dew point: RH stays at 50 % +- the curvature between samples
    np.testing.assert_allclose(frame["rel_humidity"], 0.5, atol=2e-4)
    expected_wb = [psychrolib.GetTWetBulbFromHumRatio(t, w, 101325.0)
                   for t, w in zip(frame["dry_bulb_c"][:50], frame["hum_ratio"][:50])]
    np.testing.assert_allclose(frame["wet_bulb_c"][:50], expected_wb, atol=1e-3)
    summary = frame.attrs["metadata"]["import_summary"]
    assert summary["rows_read"] == 97 and summary["rows_refused"] == 0 and summary["minutes"] == 480
    assert summary["minutes_interpolated"] == 480 - 96  # every sample but the last one's minute is a row
    assert summary["segments"] == [{"segment": 0, "start": "2017-07-03T00:00", "end": "2017-07-03T08:00",
                                    "minutes": 480}]
    assert "1 segment(s)" in printed and "segment 0: 2017-07-03T00:00 to 2017-07-03T08:00 (480 min)" in printed
    assert "rows read 97, used 97, refused 0" in printed


def test_a_gap_longer_than_max_gap_starts_a_segment_and_no_minute_is_made_up_across_it(tmp_path):
    log = base_log()
    minute = np.arange(0, 481, 5)
    log = log[(minute <= 180) | (minute >= 210)]  # a 30-min step from 03:00 to 03:30
    frame = run_import(tmp_path, log)
    rows = minutes_of(frame)
    assert np.array_equal(rows, np.r_[np.arange(180), np.arange(210, 480)])
    assert np.array_equal(frame["segment"], np.r_[np.zeros(180), np.ones(270)])
    summary = frame.attrs["metadata"]["import_summary"]
    assert [s["minutes"] for s in summary["segments"]] == [180, 270]
    assert summary["segments"][0]["end"] == "2017-07-03T03:00" and summary["segments"][1]["start"] == "2017-07-03T03:30"
    assert summary["longest_gap_min"] == 30.0 and summary["longest_step_in_segment_min"] == 5.0
    # a step of exactly max_gap is not longer than it: one segment, interpolated across
    joined = run_import(tmp_path, log, BASE_MAP, "--max-gap", "30")
    assert np.array_equal(minutes_of(joined), np.arange(480)) and set(joined["segment"]) == {0}
    np.testing.assert_allclose(joined["dry_bulb_c"], 20.0 + 0.01 * np.arange(480), atol=1e-9)


def test_refused_rows_are_counted_not_fatal(tmp_path, capsys):
    log = base_log().astype({"basin": object, "fan2": object})
    duplicate = log.iloc[[10]].assign(oat=45.0)  # the same time again, other values: the first row stands
    late = log.iloc[[3]]  # 00:15 again after 01:40: out of order
    log.loc[30, "basin"] = "NaN"
    log.loc[31, "fan2"] = ""
    log = pd.concat([log.iloc[:11], duplicate, log.iloc[11:21], late, log.iloc[21:]], ignore_index=True)
    frame = run_import(tmp_path, log)
    summary = frame.attrs["metadata"]["import_summary"]
    assert summary["rows_read"] == 99 and summary["rows_used"] == 95 and summary["rows_refused"] == 4
    assert summary["refused_by_reason"] == {"out of order": 1, "duplicated timestamp": 1, "missing value": 2}
    assert frame["dry_bulb_c"].max() < 30.0  # the duplicate's 45 °C is not in the data
    assert np.array_equal(minutes_of(frame), np.arange(480))
    assert "1 out of order; 1 duplicated timestamp; 2 missing value" in capsys.readouterr().out


# -- units, derived quantities, time zones -------------------------------------------------------

OTHER_UNITS_MAP = """\
[time]
column = "stamp"
format = "%d/%m/%Y %H:%M"
timezone = "UTC+01:00"

[pressure]
column = "baro"
unit = "hPa"

[dry_bulb]
column = "oat_f"
unit = "°F"

[dew_point]
column = "dew_k"
unit = "K"

[wet_bulb]
column = "wb_c"
unit = "°C"

[basin_temp]
column = "cws"
unit = "K"

[fan1]
column = "speed1"
unit = "%"
rated_kw = 11.0

[fan2]
column = "p2"
unit = "W"

[process_heat]
flow = { column = "flow", unit = "L/s" }
return_temp = { column = "cwr", unit = "°C" }
supply_temp = { column = "cws_c", unit = "°C" }
"""


def test_units_fan_law_flow_times_delta_t_and_the_wet_bulb_check(tmp_path):
    minutes = np.arange(0, 181, 5)
    time = START + pd.to_timedelta(minutes, unit="min")  # a fixed UTC+1 clock: the site's standard time already
    dry_c, dew_c, pressure = 25.0, 15.0, 95_000.0
    ours_wb = psychrolib.GetTWetBulbFromTDewPoint(dry_c, dew_c, pressure)
    log = pd.DataFrame({"stamp": time.strftime("%d/%m/%Y %H:%M"), "baro": pressure / 100.0, "oat_f": dry_c * 9 / 5 + 32,
                        "dew_k": dew_c + 273.15, "wb_c": ours_wb + 0.2, "cws": 300.15, "speed1": 50.0, "p2": 4400.0,
                        "flow": 85.0, "cwr": 32.5, "cws_c": 27.0})
    frame = run_import(tmp_path, log, OTHER_UNITS_MAP)
    assert frame["time"].iloc[0] == START and len(frame) == 180
    np.testing.assert_allclose(frame["dry_bulb_c"], dry_c, atol=1e-9)
    np.testing.assert_allclose(frame["dew_point_c"], dew_c, atol=1e-9)
    np.testing.assert_allclose(frame["pressure_pa"], pressure, atol=1e-6)
    np.testing.assert_allclose(frame["hum_ratio"], psychrolib.GetHumRatioFromTDewPoint(dew_c, pressure), rtol=1e-9)
    np.testing.assert_allclose(frame["basin_temp_c"], 27.0, atol=1e-9)
    np.testing.assert_allclose(frame["fan1_kw"], 11.0 * 0.5**3)  # power = rated x speed³
    np.testing.assert_allclose(frame["fan2_kw"], 4.4)
    np.testing.assert_allclose(frame["process_heat_w"], 85.0 * 0.997 * 5.5 * 4186.0)  # L/s x density x dT x c_p
    check = frame.attrs["metadata"]["import_summary"]["wet_bulb_check"]
    assert check["column"] == "wb_c" and check["rows"] == 37
    assert check["mean_difference_k"] == pytest.approx(0.2, abs=2e-3) and check["mae_k"] == pytest.approx(0.2, abs=2e-3)


WET_BULB_ONLY_MAP = BASE_MAP.replace('[rel_humidity]\ncolumn = "rh"\nunit = "%"', '[wet_bulb]\ncolumn = "wb"\nunit = "°C"')
ELEVATION_MAP = BASE_MAP.replace("pressure_pa = 101325.0", "elevation_m = 1500.0")


def test_wet_bulb_as_the_only_humidity_and_the_standard_atmosphere(tmp_path):
    log = base_log(3.0).assign(wb=18.0, oat=24.0)
    frame = run_import(tmp_path, log, WET_BULB_ONLY_MAP.replace("pressure_pa = 101325.0", "elevation_m = 1500.0"))
    pressure = psychrolib.GetStandardAtmPressure(1500.0)
    np.testing.assert_allclose(frame["pressure_pa"], pressure, rtol=1e-12)
    np.testing.assert_allclose(frame["hum_ratio"], psychrolib.GetHumRatioFromTWetBulb(24.0, 18.0, pressure), rtol=1e-9)
    np.testing.assert_allclose(frame["wet_bulb_c"], 18.0, atol=1e-3)
    assert frame.attrs["metadata"]["import_summary"]["wet_bulb_check"] is None  # nothing to compare it with


def wall_clock_log(zone: str, first_utc: str, hours: float) -> tuple[pd.DataFrame, pd.DatetimeIndex]:
    """base_log's values on the wall clock of ``zone`` (with its daylight saving) from a UTC instant."""
    utc = pd.date_range(first_utc, periods=int(hours * 12) + 1, freq="5min", tz="UTC")
    log = base_log(hours)
    log["time"] = utc.tz_convert(zone).strftime("%Y-%m-%d %H:%M:%S")
    return log, utc


@pytest.mark.parametrize("first_utc, standard_offset_h", [("2017-11-05 03:00", -5), ("2017-07-03 10:00", -5)])
def test_a_wall_clock_with_daylight_saving_becomes_standard_time(tmp_path, first_utc, standard_offset_h):
    """New York's clock: across the end of daylight saving (01:00-02:00 twice) and in summer (UTC-4 on the
    clock, UTC-5 in our data)."""
    log, utc = wall_clock_log("America/New_York", first_utc, 6.0)
    if first_utc.startswith("2017-11"):  # the clock reads 01:00 .. 01:55 twice
        assert log["time"].duplicated().sum() == 12 and (pd.to_datetime(log["time"]).diff().dt.total_seconds() < 0).any()
    frame = run_import(tmp_path, log, BASE_MAP.replace('timezone = "UTC"', 'timezone = "America/New_York"'))
    standard = (utc + pd.Timedelta(hours=standard_offset_h)).tz_localize(None)
    assert frame["time"].iloc[0] == standard[0] and len(frame) == 360 and set(frame["segment"]) == {0}
    assert frame.attrs["metadata"]["import_summary"]["rows_refused"] == 0
    np.testing.assert_allclose(frame["dry_bulb_c"], 20.0 + 0.01 * np.arange(360), atol=1e-9)


def test_a_utc_log_in_the_sites_standard_time_and_timestamps_with_offsets(tmp_path):
    log, utc = wall_clock_log("UTC", "2017-07-03 09:00", 4.0)
    anchorage = BASE_MAP.replace('timezone = "UTC"', 'timezone = "UTC"\nsite_timezone = "America/Anchorage"')
    frame = run_import(tmp_path, log, anchorage)
    assert frame["time"].iloc[0] == pd.Timestamp("2017-07-03 00:00")  # UTC-9, Alaska's standard time
    log["time"] = utc.tz_convert("Europe/Brussels").strftime("%Y-%m-%dT%H:%M:%S%z")  # +0200 on every row
    offsets = BASE_MAP.replace('timezone = "UTC"', 'timezone = "Europe/Brussels"')
    frame = run_import(tmp_path, log, offsets)
    assert frame["time"].iloc[0] == pd.Timestamp("2017-07-03 10:00")  # UTC+1, Brussels' standard time


# -- the output file -----------------------------------------------------------------------------

@pytest.mark.parametrize("suffix", ["parquet", "csv"])
def test_the_dataset_loads_with_its_segments_and_metadata(tmp_path, suffix):
    log = base_log()
    log = log[(np.arange(len(log)) < 30) | (np.arange(len(log)) > 40)]
    log_path, map_path = write(tmp_path, log)
    out = tmp_path / f"plant.{suffix}"
    assert main(["import-log", str(log_path), "--map", str(map_path), "--out", str(out),
                 "--preset", "synthetic_plant"]) == 0
    frame = load_dataset(out)
    metadata = frame.attrs["metadata"]
    assert metadata["source"] == "plant_log" and metadata["preset"] == "synthetic_plant"
    assert metadata["preset_fields"]["fan_power_max_kw"] == 11.0
    assert not {"schedule", "seed", "weather_source", "start_index"} & set(metadata)
    assert metadata["segments"] == metadata["import_summary"]["segments"] and len(metadata["segments"]) == 2
    assert metadata["map"]["dry_bulb"] == {"column": "oat", "unit": "°C"}
    pd.testing.assert_frame_equal(frame, import_log(log_path, map_path), check_like=False)
    assert "preset_fields" not in import_log(log_path, map_path).attrs["metadata"]


# -- bad input: a named error, and nothing written -----------------------------------------------

def _set(row: int, column: str, value):
    def change(log: pd.DataFrame) -> pd.DataFrame:
        log = log.astype({column: object})
        log.loc[row, column] = value
        return log
    return change


BAD_INPUT = {
    "unknown column": (None, ("[dry_bulb]\ncolumn = \"oat\"", "[dry_bulb]\ncolumn = \"outdoor\""),
                       ["log.csv", "column 'outdoor' (dry_bulb)", "not in the log's header"]),
    "unparseable time": (_set(10, "time", "2017-07-03 25:00:00"), None,
                         ["log.csv", "column 'time' (time), file line 12 (data row 11)", "'2017-07-03 25:00:00'"]),
    "unknown unit": (None, ('unit = "°C"', 'unit = "degK"'), ["map.toml", "[dry_bulb].unit", "unknown unit 'degK'"]),
    "RH above 1.05": (_set(20, "rh", 106.0), None,
                      ["log.csv", "column 'rh' (rel_humidity), file line 22 (data row 21)", "impossible relative humidity"]),
    "temperature below -60 °C": (_set(30, "oat", -61.0), None,
                                 ["log.csv", "column 'oat' (dry_bulb), file line 32", "impossible air temperature"]),
    "negative power": (_set(40, "load", -5.0), None,
                       ["log.csv", "column 'load' (process_heat.sum[0]), file line 42", "impossible power"]),
    "negative heat from flow x dT": (lambda log: log.assign(flow=10.0, cwr=log["basin"] + np.where(log.index == 9, -1.0, 5.0)),
                                     ('sum = [{ column = "load", unit = "kW" }]',
                                      'flow = { column = "flow", unit = "kg/s" }\nreturn_temp = { column = "cwr", unit = "°C" }\n'
                                      'supply_temp = { column = "basin", unit = "°C" }'),
                                     ["log.csv", "column 'cwr' (process_heat.return_temp), file line 11",
                                      "a negative process heat"]),
    "negative fan power": (_set(41, "fan2", -0.1), None, ["log.csv", "column 'fan2' (fan2), file line 43", "power"]),
    "an empty column": (lambda log: log.assign(rh=""), None,
                        ["log.csv", "column 'rh' (rel_humidity)", "the column is empty"]),
    "text for a number": (_set(5, "basin", "12,5"), None,
                          ["log.csv", "column 'basin' (basin_temp), file line 7", "'12,5' is not a finite number"]),
    "no segment long enough": (lambda log: log.iloc[:24], None,
                               ["log.csv", "no segment long enough to train on", f"at least {MIN_TRAIN_SEGMENT_MINUTES} min",
                                "the longest has 115 min"]),
    "gaps everywhere": (lambda log: log.iloc[::5], None, ["log.csv", "no segment long enough", "there are none"]),
    "dew point above the dry bulb": (lambda log: log.assign(dew=[30.0 if i == 7 else 10.0 for i in range(len(log))]),
                                     ('[rel_humidity]\ncolumn = "rh"\nunit = "%"', '[dew_point]\ncolumn = "dew"\nunit = "°C"'),
                                     ["log.csv", "column 'dew' (dew_point), file line 9", "relative humidity of"]),
    "newest first": (lambda log: log.iloc[::-1], None, ["log.csv", "column 'time'", "runs backwards"]),
    "a clock time that does not exist": (_set(3, "time", "2017-03-12 02:30:00"),
                                         ('timezone = "UTC"', 'timezone = "America/New_York"'),
                                         ["log.csv", "column 'time' (time), file line 5", "daylight-saving"]),
    "unknown map key": (None, ('[site]', '[site]\naltitude = 3'), ["map.toml", "[site]", "unknown key(s) ['altitude']"]),
    "unknown quantity": (None, ("[fan2]", "[fan3]\ncolumn = \"x\"\nunit = \"kW\"\n\n[fan2]"),
                         ["map.toml", "unknown table(s) ['fan3']"]),
    "speed without a rated power": (None, ('column = "fan1"\nunit = "kW"', 'column = "fan1"\nunit = "fraction"'),
                                    ["map.toml", "[fan1].rated_kw", "needed with a speed unit"]),
    "no pressure": (None, ("pressure_pa = 101325.0", ""), ["map.toml", "pressure", "got none"]),
    "unknown time zone": (None, ('timezone = "UTC"', 'timezone = "Mars/Olympus"'),
                          ["map.toml", "[time].timezone", "unknown time zone 'Mars/Olympus'"]),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUT))
def test_bad_input_is_a_named_error_through_the_cli_and_nothing_is_written(tmp_path, capsys, case):
    change_log, change_map, expected = BAD_INPUT[case]
    log = base_log()
    if case == "a clock time that does not exist":
        log["time"] = (pd.Timestamp("2017-03-12 01:45") + pd.to_timedelta(np.arange(len(log)) * 5, unit="min")
                       ).strftime("%Y-%m-%d %H:%M:%S")
    if change_log is not None:
        log = change_log(log)
    map_text = BASE_MAP if change_map is None else BASE_MAP.replace(*change_map)
    assert map_text != BASE_MAP or change_map is None
    log_path, map_path = write(tmp_path, log, map_text)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    before = sorted(tmp_path.rglob("*"))
    assert main(["import-log", str(log_path), "--map", str(map_path), "--out", str(out_dir / "plant.parquet")]) == 2
    error = capsys.readouterr().err
    for part in expected:
        assert part in error, f"{part!r} not in {error!r}"
    assert error.startswith("error: ") and len(error.splitlines()) == 1
    assert sorted(tmp_path.rglob("*")) == before  # nothing written, not even a temporary file


def test_missing_files_and_a_bad_max_gap(tmp_path, capsys):
    log_path, map_path = write(tmp_path, base_log())
    out = tmp_path / "plant.parquet"
    for argv, message in ((["import-log", str(tmp_path / "nope.csv"), "--map", str(map_path)], "log file not found"),
                          (["import-log", str(log_path), "--map", str(tmp_path / "nope.toml")], "map file not found"),
                          (["import-log", str(log_path), "--map", str(map_path), "--max-gap", "0"], "max_gap_min"),
                          (["import-log", str(log_path), "--map", str(map_path), "--preset", "nope"], "nope")):
        assert main([*argv, "--out", str(out)]) == 2
        assert message in capsys.readouterr().err
    assert not out.exists()


def test_error_messages_name_the_data_row_and_the_file_line_with_blank_lines(tmp_path):
    log_path, map_path = write(tmp_path, _set(12, "oat", -80.0)(base_log()))
    lines = log_path.read_text().splitlines()
    log_path.write_text("\n".join([lines[0], "", *lines[1:6], "", *lines[6:]]) + "\n")  # two blank lines
    with pytest.raises(ValueError, match=re.escape("file line 16 (data row 13)")):
        import_log(log_path, map_path)


def test_a_semicolon_log_with_its_own_missing_marker(tmp_path):
    log = base_log().astype({"basin": object})
    log.loc[7, "basin"] = "offline"
    map_text = BASE_MAP + '\n[csv]\ndelimiter = ";"\nmissing = ["offline"]\n'
    log_path, map_path = tmp_path / "log.csv", tmp_path / "map.toml"
    log.to_csv(log_path, index=False, sep=";")
    map_path.write_text(map_text, encoding="utf-8")
    frame = import_log(log_path, map_path)
    assert frame.attrs["metadata"]["import_summary"]["refused_by_reason"] == {"missing value": 1}
    assert len(frame) == 480


# -- the map template (issue 37) -------------------------------------------------------------------------------
def _edit(text: str, table: str, old: str, new: str) -> str:
    """``text`` with the first ``old`` after the line ``[table]`` (or ``# [table]``) replaced by ``new``."""
    header = re.search(rf"^(# )?\[{re.escape(table)}\]", text, flags=re.MULTILINE)
    assert header is not None, table
    at = text.index(old, header.start())
    return text[:at] + new + text[at + len(old):]


SYNTHETIC_PLANT_EDITS = [  # what an engineer does to the template for the synthetic plant's export
    ("time", '"REPLACE: the timestamp column"', '"Timestamp"'), ("time", '"ISO8601"', '"%Y-%m-%d %H:%M:%S"'),
    ("time", '"UTC"', '"America/Anchorage"'),
    ("site", '"REPLACE: the site\'s elevation above sea level [m], a number"', "7"),
    ("dry_bulb", '"REPLACE: the outdoor air temperature column"', '"OAT_K"'), ("dry_bulb", '"°C"', '"K"'),
    ("rel_humidity", '"REPLACE: the outdoor relative humidity column"', '"OA_RH"'),
    ("rel_humidity", '"%"', '"fraction"'),
    ("wet_bulb", '# [wet_bulb]', '[wet_bulb]'), ("wet_bulb", '# column = "REPLACE: the wet bulb column"',
                                                    'column = "OA_WB_K"'),
    ("wet_bulb", '# unit = "°C"', 'unit = "K"'),
    ("basin_temp", '"REPLACE: the basin (cold water) temperature column"', '"CWS_Temp_K"'),
    ("basin_temp", '"°C"', '"K"'),
    *[edit for fan in ("1", "2") for edit in (
        (f"fan{fan}", f'"REPLACE: fan {fan}\'s power or speed column"', f'"CT{fan}_Fan_Speed"'),
        (f"fan{fan}", 'unit = "kW"', 'unit = "fraction"'),
        (f"fan{fan}", '# rated_kw = "REPLACE: the fan motor\'s nameplate power [kW], a number"', "rated_kw = 11.0"))],
    ("process_heat", '"REPLACE: the chiller\'s cooling power column", unit = "kW"', '"CH1_Cooling_W", unit = "W"'),
    ("process_heat", '"REPLACE: the chiller\'s electric power column", unit = "kW"', '"CH1_Power_W", unit = "W"'),
]


def test_the_map_template_lists_every_quantity_and_unit_and_refuses_until_filled_in(tmp_path, capsys):
    from coolingtower_env.plant import log_map

    path = tmp_path / "plant_map.toml"
    assert main(["import-log", "--template", str(path)]) == 0
    assert "fill in each REPLACE" in capsys.readouterr().out
    template = path.read_text(encoding="utf-8")
    assert template == log_map.MAP_TEMPLATE
    header = "\n".join(line for line in template.splitlines() if line.startswith("#"))
    comments = "\n".join(line.partition("#")[2] for line in template.splitlines())
    for table in log_map.TABLES:  # each quantity named in the comments and present as a table to fill in
        assert re.search(rf"\b{table}\b", header) and re.search(rf"^(# )?\[{table}\]", template, re.MULTILINE), table
    units = {*log_map._CELSIUS, *log_map._WATTS, *log_map._FRACTION, *log_map._PASCAL, *log_map._KG_PER_KG,
             *log_map.MASS_FLOW_UNITS}
    assert not [unit for unit in units if not re.search(rf"(?<![\w/°]){re.escape(unit)}(?![\w/])", comments)]
    with pytest.raises(ValueError, match=r"\[site\]\.elevation_m: must be a number .* got \"REPLACE"):
        log_map.read_map(path)  # unfilled, it names the first value to fill in
    assert main(["import-log", "--template", str(path)]) == 2  # never overwrites (a map being edited)
    assert "exists" in capsys.readouterr().err and path.read_text(encoding="utf-8") == template


def test_the_template_after_the_obvious_edits_imports_the_plant_as_its_own_map_does(tmp_path):
    from coolingtower_env.plant.log_map import MAP_TEMPLATE, read_map
    from coolingtower_env.plant.synthetic import write_synthetic_plant

    paths = write_synthetic_plant(tmp_path / "plant", seed=0, days=10)
    edited = MAP_TEMPLATE
    for table, old, new in SYNTHETIC_PLANT_EDITS:
        edited = _edit(edited, table, old, new)
    assert "REPLACE" not in "\n".join(line.partition("#")[0] for line in edited.splitlines())
    (tmp_path / "edited.toml").write_text(edited, encoding="utf-8")
    read_map(tmp_path / "edited.toml")
    ours, theirs = import_log(paths["log"], tmp_path / "edited.toml"), import_log(paths["log"], paths["map"])
    pd.testing.assert_frame_equal(ours, theirs)
