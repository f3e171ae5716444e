"""Preset files: save_preset / load_preset round trips, get_preset by path, and the refusals (issue 27)."""

from __future__ import annotations

import json
import math

import pytest

from coolingtower_env.tower.presets import PRESETS, get_preset, load_preset, preset_to_fields, save_preset


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_a_named_preset_round_trips_to_the_shared_instance(name, tmp_path):
    path = save_preset(PRESETS[name], tmp_path / f"{name}.json")
    assert json.loads(path.read_text()) == preset_to_fields(PRESETS[name])
    assert load_preset(path) is PRESETS[name]


def test_a_custom_preset_round_trips_and_get_preset_takes_its_path(tmp_path):
    custom = PRESETS["package"].replace(name="my_plant", basin_volume_m3=12.5, process_heat_w=2.1e6,
                                        fan_power_max_kw=11.0, fan_levels_kw=(0.0, 5.5, 11.0), ntu_c=1.9)
    path = save_preset(custom, tmp_path / "calibration" / "preset.json")
    loaded = load_preset(path)
    assert loaded == custom and loaded.fan_levels_kw == (0.0, 5.5, 11.0)
    assert get_preset(path) == custom  # a PathLike
    assert get_preset(str(path)) == custom  # a str ending in .json
    with pytest.raises(FileNotFoundError, match="missing.json"):
        get_preset(str(tmp_path / "missing.json"))


def test_a_file_written_before_the_load_meter_and_the_cells_reads_as_true_loads_and_identical_cells(tmp_path):
    metered = PRESETS["package"].replace(name="metered", load_scale=0.9, load_offset_w=-1500.0, fan2_flow_ratio=0.8)
    path = save_preset(metered, tmp_path / "preset.json")
    assert load_preset(path) == metered
    fields = preset_to_fields(metered)
    for field in ("load_scale", "load_offset_w", "fan2_flow_ratio"):
        fields.pop(field)
    path.write_text(json.dumps(fields))
    older = load_preset(path)
    assert (older.load_scale, older.load_offset_w, older.fan2_flow_ratio) == (1.0, 0.0, 1.0)
    assert older == metered.replace(load_scale=1.0, load_offset_w=0.0, fan2_flow_ratio=1.0)


def _written(tmp_path, change) -> str:
    fields = preset_to_fields(PRESETS["package"])
    change(fields)
    path = tmp_path / "preset.json"
    path.write_text(json.dumps(fields))
    return str(path)


BAD_FILES = {
    "missing field": (lambda f: f.pop("ntu_n"), r"preset field\(s\) \['ntu_n'\] missing"),
    "unknown field": (lambda f: f.update(fan_count=2), r"unknown preset fields \['fan_count'\]"),
    "negative volume": (lambda f: f.update(basin_volume_m3=-4.0),
                        r"TowerPreset.basin_volume_m3 must be a positive finite number, got -4.0"),
    "zero water flow": (lambda f: f.update(water_flow_kg_s=0), "TowerPreset.water_flow_kg_s must be a positive"),
    "levels above the maximum": (lambda f: f.update(fan_levels_kw=[0.0, 0.5]), "fan_levels_kw .* must lie in"),
    "text for a number": (lambda f: f.update(ntu_c="1.5"), r"field 'ntu_c' must be a finite number, got '1.5'"),
    "NaN": (lambda f: f.update(ntu_n=math.nan), r"field 'ntu_n' must be a finite number, got nan"),
    "unknown mode": (lambda f: f.update(heat_rejection="poppe"), "heat_rejection must be"),
    "a meter scale of zero": (lambda f: f.update(load_scale=0.0), "TowerPreset.load_scale must be a positive"),
    "a negative fan 2": (lambda f: f.update(fan2_flow_ratio=-0.5),
                         r"TowerPreset.fan2_flow_ratio must be a positive finite number, got -0.5"),
}


@pytest.mark.parametrize("case", BAD_FILES)
def test_a_bad_preset_file_is_refused_naming_the_file_and_the_field(case, tmp_path):
    change, message = BAD_FILES[case]
    path = _written(tmp_path, change)
    for read in (load_preset, get_preset):
        with pytest.raises(ValueError, match=message) as error:
            read(path)
        assert path in str(error.value)


def test_not_json_and_wrong_suffix_are_refused(tmp_path):
    path = tmp_path / "preset.json"
    path.write_text("{name: paper")
    with pytest.raises(ValueError, match="not a JSON preset file"):
        load_preset(path)
    with pytest.raises(ValueError, match="must end in .json"):
        save_preset(PRESETS["paper"], tmp_path / "preset.toml")


def test_a_preset_that_json_cannot_hold_is_not_written_and_the_old_file_stays(tmp_path):
    path = save_preset(PRESETS["paper"], tmp_path / "preset.json")
    before = path.read_bytes()
    with pytest.raises(ValueError, match="Out of range float values are not JSON compliant"):
        save_preset(PRESETS["paper"].replace(ntu_n=math.nan), path)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["preset.json"]


def test_the_envs_and_simulate_take_a_preset_file(tmp_path):
    import gymnasium as gym
    import numpy as np

    import coolingtower_env  # noqa: F401 (registers the ids)
    from coolingtower.cli import main
    from coolingtower_env.data.format import load_dataset

    custom = PRESETS["paper"].replace(name="my_plant", basin_volume_m3=500.0, range_k=7.0)
    path = save_preset(custom, tmp_path / "preset.json")
    by_file, by_object = (gym.make("CoolingTower-v0", preset=preset) for preset in (str(path), custom))
    assert by_file.unwrapped.task.preset == custom
    np.testing.assert_array_equal(by_file.reset(options={"start": "2017-04-02"})[0],
                                  by_object.reset(options={"start": "2017-04-02"})[0])
    action = np.array([120.0, 60.0], dtype=np.float32)
    np.testing.assert_array_equal(by_file.step(action)[0], by_object.step(action)[0])
    data = tmp_path / "data.parquet"
    assert main(["simulate", "--days", "0.1", "--preset", str(path), "--out", str(data)]) == 0
    assert load_dataset(data).attrs["metadata"]["preset_fields"] == preset_to_fields(custom)
