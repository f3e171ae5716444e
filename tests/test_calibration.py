"""Calibration of a plant's white box (``coolingtower calibrate``), in miniature: a few days of the synthetic
plant simulated on the minute grid and cut into segments, so that the answer is known."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pvlib
import pytest

import coolingtower_env  # noqa: F401  (registers the ids)
from coolingtower.cli import main
from coolingtower_env import PRESETS, load_weather, simulate
from coolingtower_env.data.format import save_dataset
from coolingtower_env.data.generate import generate_dataset
from coolingtower_env.tower.presets import load_preset
from surrogates.calibration import calibrate, nameplate_preset

TRUTH = PRESETS["synthetic_plant"]
SAND_POINT = Path(pvlib.__file__).parent / "data" / "703165TY.csv"
FIELDS = ("design_air_flow_kg_s", "natural_air_flow_kg_s", "ntu_c", "ntu_n", "basin_volume_m3")


def _cut(frame, gap_from_day: float = 3.5, gap_to_day: float = 3.6):
    """The frame with the minutes between the two days removed: segments 0 and 1."""
    minutes = np.arange(len(frame))
    keep = (minutes < gap_from_day * 1440) | (minutes >= gap_to_day * 1440)
    cut = frame[keep].reset_index(drop=True).assign(segment=(minutes[keep] >= gap_to_day * 1440).astype(np.int64))
    cut.attrs["metadata"] = frame.attrs["metadata"]
    return cut


@pytest.fixture(scope="module")
def plant_frame():
    """Six days of the synthetic plant (rich fans, the chiller load, Sand Point weather, 0.05 K noise)."""
    frame = generate_dataset(schedule="rich", days=6, seed=5, preset=TRUTH, start="2017-06-01", noise_std_k=0.05,
                             load_profile="chiller", weather=SAND_POINT)
    return _cut(frame)


def test_the_fit_recovers_the_plants_constants_from_nameplate_data(plant_frame):
    model, report, table = calibrate(plant_frame, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s)
    start = nameplate_preset(11.0, report["nameplate"]["design_load_w"], water_flow_kg_s=TRUTH.water_flow_kg_s)
    fitted = model.fitted_preset()
    for field in FIELDS:
        entry = report["fitted"][field]
        assert entry["value"] == getattr(fitted, field) == report["preset"][field], field
        assert entry["identifiable"] and entry["why_not"] is None, (field, entry)
        assert abs(entry["value"] / getattr(TRUTH, field) - 1.0) < 0.01, (field, entry["value"])
        assert entry["initial"] == getattr(start, field)
        # started away from the answer: the fit did the work
        assert abs(entry["initial"] / getattr(TRUTH, field) - 1.0) > 0.05 or field == "design_air_flow_kg_s"
    assert report["mae_held_out"]["mae_1440min_k"] < 0.02 and report["mae_train"]["runs"] > 0
    assert set(table["segment"]) == {1} and report["split"]["held_out_from"] == "2017-06-04T14:24"
    # the right model leaves the sensor noise: white residuals (0.98 on the imported log, fans seen late)
    assert report["fit"]["segment_minutes"] == 360 and abs(report["residual_lag1_autocorrelation"]) < 0.1
    # the fitted preset is a tower: its simulation reproduces the held-out measurement
    held = plant_frame[plant_frame["segment"] == 1]
    rerun = simulate(held[["fan1_kw", "fan2_kw"]].to_numpy()[1:], load_weather(SAND_POINT), preset=fitted,
                     basin_temp0_c=held["basin_temp_c"].iloc[0],
                     start=int(load_weather(SAND_POINT).index_of(held["time"].iloc[1])),
                     process_heat_w=held["process_heat_w"].to_numpy()[1:])
    assert np.abs(rerun - held["basin_temp_c"].to_numpy()[1:]).mean() < 0.02


def test_the_ntu_exponent_is_not_identifiable_when_the_fans_never_move(plant_frame):
    """Fans held at 60 %: the air flow varies only with the air's density, so n in NTU = c (m_w/m_a)^(1+n)
    has nothing to be fitted on, and the report says so."""
    held = plant_frame.copy()
    held.attrs["metadata"] = plant_frame.attrs["metadata"]
    weather = load_weather(SAND_POINT)
    fans = np.full((len(held), 2), 6.6)
    rows = held["segment"].to_numpy()
    for segment in (0, 1):
        part = np.flatnonzero(rows == segment)
        first = int(weather.index_of(held["time"].iloc[part[0]]))
        temps = simulate(fans[part], weather, preset=TRUTH, start=first,
                         process_heat_w=held["process_heat_w"].to_numpy()[part])
        held.loc[part, "basin_temp_c"] = temps
        held.loc[part, "basin_temp_noisy_c"] = temps + np.random.default_rng(segment).normal(0, 0.05, len(part))
    held[["fan1_kw", "fan2_kw"]] = fans
    _, report, _ = calibrate(held, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s)
    exponent = report["fitted"]["ntu_n"]
    assert not exponent["identifiable"], exponent
    assert "standard error" in exponent["why_not"] or "bound" in exponent["why_not"]
    assert report["fitted"]["basin_volume_m3"]["identifiable"]


def test_a_biased_load_meter_is_found_with_fit_load(plant_frame):
    metered = plant_frame.copy()
    metered.attrs["metadata"] = plant_frame.attrs["metadata"]
    metered["process_heat_w"] = plant_frame["process_heat_w"] / 1.15  # the meter reads 13 % low
    model, report, _ = calibrate(metered, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s, fit_load=True,
                                 design_load_w=2.0e6)
    assert report["fitted"]["load_scale"]["value"] == pytest.approx(1.15, rel=0.03)
    assert abs(report["fitted"]["load_offset_w"]["value"]) < 0.03 * 2.0e6
    # the preset carries the meter, so the plant's envs and models correct the logged load as the fit did
    fitted = model.fitted_preset()
    for field in ("load_scale", "load_offset_w"):
        assert report["preset"][field] == getattr(fitted, field) == report["fitted"][field]["value"]
    held = metered[metered["segment"] == 1]
    weather = load_weather(SAND_POINT)

    def held_out_mae_k(preset):
        rerun = simulate(held[["fan1_kw", "fan2_kw"]].to_numpy()[1:], weather, preset=preset,
                         basin_temp0_c=held["basin_temp_c"].iloc[0], start=int(weather.index_of(held["time"].iloc[1])),
                         process_heat_w=held["process_heat_w"].to_numpy()[1:])
        return np.abs(rerun - held["basin_temp_c"].to_numpy()[1:]).mean()

    assert held_out_mae_k(fitted) < 0.02
    assert held_out_mae_k(fitted.replace(load_scale=1.0, load_offset_w=0.0)) > 0.1


def test_a_meter_degenerate_with_the_air_flows_is_broken_by_holding_one_unknown():
    """Saturated air leaving at T_b + range: the heat rejected is linear in the air flow, so the meter's scale and
    offset, and both air flows, can all be scaled together without changing a single residual. Holding all four at
    the nameplate (they are all undetermined) throws away the meter; holding the one with the largest share in
    what the data do not fix determines the rest, relative to it."""
    truth = TRUTH.replace(heat_rejection="saturated_hot_water", range_k=3.0)
    frame = _cut(generate_dataset(schedule="rich", days=6, seed=5, preset=truth, start="2017-06-01",
                                  noise_std_k=0.05, load_profile="chiller", weather=SAND_POINT))
    frame["process_heat_w"] /= 1.15  # the meter reads 13 % low
    model, report, _ = calibrate(frame, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s, fit_load=True,
                                 heat_rejection="saturated_hot_water", design_load_w=2.0e6, bootstrap=0)
    fixed = report["identifiability"]["fixed"]
    assert len(fixed) == 1 and "combination" in next(iter(fixed.values()))["why"], fixed
    (held,) = fixed
    partners = [field for field, entry in report["fitted"].items()
                if entry["status"] == "fitted" and "together with" in (entry["why_not"] or "")]
    assert partners, report["fitted"]
    for field in partners:
        assert not report["fitted"][field]["identifiable"] and held in report["fitted"][field]["why_not"]
    # the ratio the data fix is the truth's: the load scale over the design air flow
    ratio = report["preset"]["load_scale"] / report["preset"]["design_air_flow_kg_s"]
    assert ratio == pytest.approx(1.15 / truth.design_air_flow_kg_s, rel=0.03)
    assert report["mae_held_out"]["mae_1440min_k"] < 0.05


def test_with_both_autos_each_structure_is_scored_with_the_meter_it_keeps(plant_frame):
    """The meter reads 13 % low: each structure is fitted with and without it on the same validation days, and judged
    with what it keeps, so the tower's own structure is not judged without the meter it needs."""
    metered = plant_frame.copy()
    metered.attrs["metadata"] = plant_frame.attrs["metadata"]
    metered["process_heat_w"] = plant_frame["process_heat_w"] / 1.15
    _, report, _ = calibrate(metered, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s, fit_load="auto",
                             heat_rejection="auto", design_load_w=2.0e6, bootstrap=0)
    structure, meter = report["structure"], report["load_meter"]
    assert structure["chosen"] == meter["structure"] == "effectiveness_ntu" == report["nameplate"]["heat_rejection"]
    assert meter["chosen"] == "with" and structure["candidates"]["effectiveness_ntu"]["load_meter"] == "with"
    assert structure["candidates"]["effectiveness_ntu"]["validation_rmse_k"] == meter["candidates"]["with"][
        "validation_rmse_k"] <= 0.9 * meter["candidates"]["without"]["validation_rmse_k"]
    assert {entry["load_meter"] for entry in structure["candidates"].values()} <= {"with", "without"}
    assert report["preset"]["load_scale"] == pytest.approx(1.15, rel=0.03)


@pytest.mark.parametrize("meter_scale", [1.0, 1.15])
def test_fit_load_auto_fits_the_meter_only_where_it_predicts_better(plant_frame, meter_scale):
    metered = plant_frame.copy()
    metered.attrs["metadata"] = plant_frame.attrs["metadata"]
    metered["process_heat_w"] = plant_frame["process_heat_w"] / meter_scale
    _, report, _ = calibrate(metered, rated_fan_kw=11.0, water_flow_kg_s=TRUTH.water_flow_kg_s, fit_load="auto",
                             design_load_w=2.0e6, bootstrap=0)
    meter = report["load_meter"]
    rmse = {option: entry["validation_rmse_k"] for option, entry in meter["candidates"].items()}
    biased = meter_scale != 1.0
    assert meter["chosen"] == ("with" if biased else "without"), rmse
    assert (rmse["with"] <= 0.9 * rmse["without"]) == biased
    assert ("load_scale" in report["fitted"]) == biased
    assert report["preset"]["load_scale"] == (pytest.approx(1.15, rel=0.03) if biased else 1.0)
    with pytest.raises(ValueError, match="fit_load must be True, False or 'auto', got 'yes'"):
        calibrate(metered, rated_fan_kw=11.0, fit_load="yes")


def test_the_cli_writes_a_preset_every_env_takes(plant_frame, tmp_path, capsys):
    data = save_dataset(plant_frame, tmp_path / "plant.parquet")
    out = tmp_path / "calibration"
    assert main(["calibrate", "--data", str(data), "--rated-fan-kw", "11", "--water-flow-kg-s", "85",
                 "--name", "plant", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "design_air_flow_kg_s" in printed and "free-run MAE, held-out" in printed
    assert sorted(path.name for path in out.iterdir()) == ["calibration.json", "calibration.png", "excluded_days.json",
                                                            "held_out.csv", "preset.json", "residual_days.csv",
                                                            "residual_segments.csv"]
    preset = load_preset(out / "preset.json")
    report = json.loads((out / "calibration.json").read_text())
    assert preset.name == "plant" and preset.fan_power_max_kw == 11.0
    assert preset.ntu_c == report["fitted"]["ntu_c"]["value"]
    env = gym.make("CoolingTowerLoad-v0", preset=str(out / "preset.json"), plant_log=str(data))
    assert env.action_space.high.tolist() == [11.0, 11.0]
    env.reset(seed=0)
    assert np.isfinite(env.step(np.array([5.0, 5.0], dtype=np.float32))[1])


@pytest.mark.parametrize("arguments, message", [
    (["--rated-fan-kw", "9"], r"rated_fan_kw 9 kW is below the logged fan power 1\d\.\d+ kW at 2017-06-0"),
    (["--rated-fan-kw", "11", "--validate-from", "2017-07-01"], r"validate_from '2017-07-01' lies outside the data"),
    (["--rated-fan-kw", "11", "--water-flow-kg-s", "-3"], r"water_flow_kg_s must be a positive number, got -3.0"),
    (["--rated-fan-kw", "0"], r"rated_fan_kw must be a positive number, got 0.0"),
])
def test_refusals_write_nothing(plant_frame, tmp_path, capsys, arguments, message):
    data = save_dataset(plant_frame, tmp_path / "plant.parquet")
    out = tmp_path / "calibration"
    assert main(["calibrate", "--data", str(data), *arguments, "--out", str(out)]) == 2
    assert __import__("re").search(message, capsys.readouterr().err)
    assert not out.exists()
