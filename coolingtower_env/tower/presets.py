"""Tower parameter presets: frozen dataclasses, one field per physical constant, with units.

``PRESETS["paper"]`` is the 33 MW industrial tower of Lahariya et al. (2022) with the
constants of the authors' published simulator; ``PRESETS["package"]`` is a small
packaged tower (40 kW) with a Braun effectiveness-NTU heat exchange; ``PRESETS["synthetic_plant"]``
is the "foreign" plant of :mod:`coolingtower_env.plant.synthetic` (a chiller plant's tower, constants
below), the known answer that log import and calibration are tested against. The numba kernels
receive a preset as a flat float64 vector (:meth:`TowerPreset.as_vector`); the
``P_*`` indices below name its entries.
"""

from __future__ import annotations

import dataclasses
import json
import math
import numbers
import os
from pathlib import Path
from typing import Any, Literal

import numpy as np

from coolingtower_env.tower import psychrometrics as psy
from coolingtower_env.utils.files import atomic_write

WATER_SPECIFIC_HEAT_J_KG_K = 4186.0
WATER_DENSITY_KG_M3 = 997.0

AIRFLOW_FAN_LAW = 0  # V = (2 eta A_fr^2 P / (K rho))^(1/3) per fan, from eta P = dp V
AIRFLOW_DESIGN_POINT = 1  # m = m_des/n (P/P_des)^(1/3) (rho/rho_des)^(2/3) per fan
HEAT_SATURATED_HOT_WATER = 0
HEAT_EFFECTIVENESS_NTU = 1
HEAT_MERKEL = 2

AirflowModel = Literal["fan_law", "design_point"]
HeatRejectionMode = Literal["saturated_hot_water", "effectiveness_ntu", "merkel"]
HEAT_REJECTION_MODES: dict[str, int] = {"saturated_hot_water": HEAT_SATURATED_HOT_WATER,
                                        "effectiveness_ntu": HEAT_EFFECTIVENESS_NTU, "merkel": HEAT_MERKEL}
"""Each heat-rejection mode and its code in the preset vector (``P_HEAT_MODE``; SPEC §2, physics module docstring)."""
NTU_MODES = ("effectiveness_ntu", "merkel")
"""The modes whose exchange is NTU = c (m_w / m_a)^(1 + n) (``water_flow_kg_s``, ``ntu_c``, ``ntu_n``)."""


@dataclasses.dataclass(frozen=True)
class TowerPreset:
    """Physical constants of one induced-draft tower (all SI unless the name says otherwise).

    ``heat_rejection`` (:mod:`coolingtower_env.tower.physics` has the equations): "saturated_hot_water", the air
    leaves saturated at T_b + ``range_k``; "effectiveness_ntu", Braun's effectiveness with NTU = c (m_w / m_a)^(1 + n);
    "merkel", the counterflow Merkel fill integrated over its height, Me = NTU m_a / m_w = c (m_w / m_a)^n =
    the integral from T_wo to T_wi of c_w dT / (h_sat(T) - h_a(T)) (Lewis factor 1, no evaporation loss), with
    the same ``water_flow_kg_s``, ``ntu_c`` and ``ntu_n``.
    """

    name: str
    basin_volume_m3: float
    """Water volume V_w in the basin and circuit [m³]."""
    process_heat_w: float
    """Default process heat Q_p delivered to the water [W]."""
    fan_power_max_kw: float
    """Upper bound of each fan's electric power, the action's high [kW]."""
    fan_levels_kw: tuple[float, ...]
    """Discrete fan levels of CoolingTowerDiscrete-v0 and of the 'paper' schedule [kW], 0 = off."""
    airflow_model: AirflowModel
    natural_air_flow_kg_s: float
    """Free-convection dry-air flow floor when the fans are (nearly) off [kg/s]; <0 = derive."""
    heat_rejection: HeatRejectionMode
    n_fans: int = 2
    fan2_flow_ratio: float = 1.0
    """Fan 2's dry-air flow over fan 1's at the same power and air [-] (both airflow models): 1 for identical
    cells; a calibration fits it where the cells differ (fills, fans, louvres, a damaged cell), as one cell
    cooling better than the other shows up in a log as the basin depending on which fan leads."""
    # fan law ("fan_law")
    frontal_area_m2: float = 0.0
    """Tower frontal area A_fr per fan cell [m²]."""
    fan_diameter_m: float = 0.0
    eliminator_k: float = 0.0
    """Drift-eliminator loss coefficient K_el [-]."""
    fan_efficiency: float = 0.0
    motor_efficiency: float = 0.0
    density_exponent: float = 2.0
    """e in m = (2 eta A² P rho^e / K)^(1/3); 2 is dimensionally right, 1 is the authors' code."""
    # design point ("design_point")
    design_air_flow_kg_s: float = 0.0
    """Dry-air flow of all fans together at design fan power and density [kg/s]."""
    design_fan_power_kw: float = 0.0
    design_air_density_kg_m3: float = 0.0
    # heat rejection
    range_k: float = 0.0
    """Hot-water range dT_range above the basin for 'saturated_hot_water' [K]."""
    water_flow_kg_s: float = 0.0
    """Circulating water flow m_w for 'effectiveness_ntu' and 'merkel' (and T_wi = T_b + Q_p/(m_w c_w)) [kg/s]."""
    ntu_c: float = 0.0
    ntu_n: float = 0.0
    """NTU = c (m_w / m_a)^(1 + n) (Braun, Klein & Mitchell 1989); for 'merkel' the Merkel number
    Me = KaV/L = c (L/G)^n, the same c and n."""
    # operating band and flexibility (paper eqs. 6-7)
    basin_temp_min_c: float = 9.0
    basin_temp_max_c: float = 36.0
    flexibility_factor: float = 0.6
    """k = 1/eta in SoC = k (T_b - T_b,min) and RoC = k dT_b/dt [K/h]."""
    water_specific_heat_j_kg_k: float = WATER_SPECIFIC_HEAT_J_KG_K
    water_density_kg_m3: float = WATER_DENSITY_KG_M3
    # the load meter (``calibrate --fit-load``)
    load_scale: float = 1.0
    """The heat the water takes per watt of the load it is given [-]: Q_p,true = max(load_scale Q_p +
    load_offset_w, 0), a calibrated load meter's correction applied by every physics path to every load (a
    log's, a profile's, ``process_heat_w``); 1 and 0 where the loads are true."""
    load_offset_w: float = 0.0
    """The load meter's offset [W] (``load_scale``)."""

    def __post_init__(self) -> None:
        positive = ["basin_volume_m3", "fan_power_max_kw", "water_specific_heat_j_kg_k", "water_density_kg_m3",
                    "load_scale", "fan2_flow_ratio"]
        if self.airflow_model == "fan_law":
            positive += ["frontal_area_m2", "fan_diameter_m", "fan_efficiency", "motor_efficiency"]
        elif self.airflow_model == "design_point":
            positive += ["design_air_flow_kg_s", "design_fan_power_kw", "design_air_density_kg_m3"]
        else:
            raise ValueError(f"airflow_model must be 'fan_law' or 'design_point', got {self.airflow_model!r}")
        if self.heat_rejection == "saturated_hot_water":
            positive += ["range_k"]
        elif self.heat_rejection in NTU_MODES:
            positive += ["water_flow_kg_s", "ntu_c"]
        else:
            raise ValueError(f"heat_rejection must be one of {list(HEAT_REJECTION_MODES)}, got {self.heat_rejection!r}")
        for field in positive:
            value = getattr(self, field)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"TowerPreset.{field} must be a positive finite number, got {value!r}")
        if not (isinstance(self.load_offset_w, (int, float)) and math.isfinite(self.load_offset_w)):
            raise ValueError(f"TowerPreset.load_offset_w must be a finite number [W], got {self.load_offset_w!r}")
        if self.n_fans != 2:
            raise ValueError(f"TowerPreset.n_fans must be 2 (the env has two fan actions), got {self.n_fans!r}")
        if not self.basin_temp_min_c < self.basin_temp_max_c:
            raise ValueError(f"basin_temp_min_c ({self.basin_temp_min_c}) must be below "
                             f"basin_temp_max_c ({self.basin_temp_max_c})")
        if any(not 0 <= level <= self.fan_power_max_kw for level in self.fan_levels_kw):
            raise ValueError(f"fan_levels_kw {self.fan_levels_kw} must lie in [0, fan_power_max_kw="
                             f"{self.fan_power_max_kw}]")

    @property
    def thermal_mass_j_k(self) -> float:
        """C = rho_w V_w c_w [J/K]."""
        return self.water_density_kg_m3 * self.basin_volume_m3 * self.water_specific_heat_j_kg_k

    @property
    def fan_loss_coefficient(self) -> float:
        """K = 6.5 + K_el + 2 (A_fr/A_fan)² of the fan law [-]."""
        fan_area_m2 = math.pi * self.fan_diameter_m**2 / 4.0
        return 6.5 + self.eliminator_k + 2.0 * (self.frontal_area_m2 / fan_area_m2) ** 2

    def replace(self, **changes) -> "TowerPreset":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def as_vector(self) -> np.ndarray:
        """The flat float64 parameter vector the numba kernels read (indices ``P_*``)."""
        vector = np.zeros(N_PARAMS)
        vector[P_AIRFLOW_MODEL] = AIRFLOW_FAN_LAW if self.airflow_model == "fan_law" else AIRFLOW_DESIGN_POINT
        vector[P_HEAT_MODE] = HEAT_REJECTION_MODES[self.heat_rejection]
        vector[P_THERMAL_MASS] = self.thermal_mass_j_k
        vector[P_WATER_CP] = self.water_specific_heat_j_kg_k
        # dry-air flow = P_FLOW_COEF (P_1^(1/3) + r P_2^(1/3)) x air factor (physics.inlet_air), r fan2_flow_ratio
        if self.airflow_model == "fan_law":
            eta = self.fan_efficiency * self.motor_efficiency
            vector[P_FLOW_COEF] = (2.0 * eta * self.frontal_area_m2**2 / self.fan_loss_coefficient) ** (1 / 3)
            vector[P_DENSITY_EXP] = self.density_exponent
        else:
            per_fan_kg_s = self.design_air_flow_kg_s / self.n_fans
            vector[P_FLOW_COEF] = (per_fan_kg_s / (self.design_fan_power_kw * 1000.0) ** (1 / 3)
                                   / self.design_air_density_kg_m3 ** (2 / 3))
            vector[P_DENSITY_EXP] = 2.0
        vector[P_NATURAL_FLOW] = self.natural_air_flow_kg_s
        vector[P_RANGE] = self.range_k
        vector[P_WATER_FLOW] = self.water_flow_kg_s
        vector[P_NTU_C] = self.ntu_c
        vector[P_NTU_N] = self.ntu_n
        vector[P_LOAD_SCALE] = self.load_scale
        vector[P_LOAD_OFFSET_W] = self.load_offset_w
        vector[P_FAN2_FLOW_RATIO] = self.fan2_flow_ratio
        return vector


(P_AIRFLOW_MODEL, P_HEAT_MODE, P_THERMAL_MASS, P_WATER_CP, P_FLOW_COEF, P_DENSITY_EXP,
 P_NATURAL_FLOW, P_RANGE, P_WATER_FLOW, P_NTU_C, P_NTU_N, P_LOAD_SCALE, P_LOAD_OFFSET_W, P_FAN2_FLOW_RATIO) = range(14)
N_PARAMS = 14


def _design_density_kg_m3() -> float:
    """Moist-air density at the CTI 95/85/78 °F design point: 35 °C dry bulb, 25.56 °C wet bulb, 101,325 Pa."""
    hum_ratio = psy.hum_ratio_from_wet_bulb_scalar(35.0, 25.56, 101_325.0)
    return psy.moist_air_density_scalar(35.0, hum_ratio, 101_325.0)


def _paper_natural_flow_kg_s() -> float:
    """Half the dry-air flow of one paper fan at 110 kW, at 20 °C, 50 % RH, 101,325 Pa."""
    hum_ratio = psy.hum_ratio_from_rel_humidity_scalar(20.0, 0.5, 101_325.0)
    density = psy.moist_air_density_scalar(20.0, hum_ratio, 101_325.0)
    eta = 0.55 * 0.95
    fan_area = math.pi * 6.2**2 / 4.0
    loss = 6.5 + 1.0 + 2.0 * (132.0 / fan_area) ** 2
    moist_flow = (2.0 * eta * 132.0**2 * 110_000.0 * density**2 / loss) ** (1 / 3)
    return 0.5 * moist_flow / (1.0 + hum_ratio)


PAPER_LEVELS_KW = (0.0, 100.0, 150.0, 200.0, 250.0)
# The synthetic plant: a two-cell tower rejecting a chiller plant's ~2 MW (2.0 MW nominal Q_p; the
# "chiller" load profile moves it between ~0.4 and ~2.3 MW), two 11 kW fans.
SYNTHETIC_PLANT_WATER_FLOW_KG_S = 85.0
"""Condenser-water flow [kg/s]: a 5.6 K (10 °F) range at 2 MW, the usual chiller design (~3 gpm/ton)."""
SYNTHETIC_PLANT_AIR_FLOW_KG_S = 80.0
"""Dry air of both fans at 11 kW each and the CTI design density [kg/s]: ~35 m³/s per fan at ~150 Pa
and a fan-motor efficiency ~0.5 (P = dp V / eta ~ 10 kW); L/G = 85/80 ~ 1.1 at design."""
SYNTHETIC_PLANT_VOLUME_M3 = 50.0
"""Basin (~30 m³) and condenser-water circuit (~20 m³) [m³]: time constants 18-22 min with both fans
running, ~50 min with the fans off (free convection only)."""
# NTU = 1.6 (m_w/m_a)^0.4 (c = 1.6, n = -0.6, inside Braun's range of fitted towers): ~1.6 at design,
# effectiveness ~0.6; the free-convection floor is 10 % of the design air flow (as "package").

PRESETS: dict[str, TowerPreset] = {
    "paper": TowerPreset(
        name="paper",
        basin_volume_m3=900.0,
        process_heat_w=33e6,
        fan_power_max_kw=250.0,
        fan_levels_kw=PAPER_LEVELS_KW,
        airflow_model="fan_law",
        natural_air_flow_kg_s=_paper_natural_flow_kg_s(),
        heat_rejection="saturated_hot_water",
        frontal_area_m2=132.0,
        fan_diameter_m=6.2,
        eliminator_k=1.0,
        fan_efficiency=0.55,
        motor_efficiency=0.95,
        density_exponent=2.0,
        range_k=9.0,
    ),
    "package": TowerPreset(
        name="package",
        basin_volume_m3=4.0,
        process_heat_w=40e3,
        fan_power_max_kw=0.25,
        fan_levels_kw=tuple(level / 1000.0 for level in PAPER_LEVELS_KW),
        airflow_model="design_point",
        natural_air_flow_kg_s=0.1 * 1.468,
        heat_rejection="effectiveness_ntu",
        design_air_flow_kg_s=1.468,
        design_fan_power_kw=0.25,
        design_air_density_kg_m3=_design_density_kg_m3(),
        water_flow_kg_s=2.05,
        ntu_c=1.534,
        ntu_n=-0.6,
    ),
    "synthetic_plant": TowerPreset(
        name="synthetic_plant",
        basin_volume_m3=SYNTHETIC_PLANT_VOLUME_M3,
        process_heat_w=2.0e6,
        fan_power_max_kw=11.0,
        fan_levels_kw=tuple(11.0 * level / 250.0 for level in PAPER_LEVELS_KW),
        airflow_model="design_point",
        natural_air_flow_kg_s=0.1 * SYNTHETIC_PLANT_AIR_FLOW_KG_S,
        heat_rejection="effectiveness_ntu",
        design_air_flow_kg_s=SYNTHETIC_PLANT_AIR_FLOW_KG_S,
        design_fan_power_kw=11.0,
        design_air_density_kg_m3=_design_density_kg_m3(),
        water_flow_kg_s=SYNTHETIC_PLANT_WATER_FLOW_KG_S,
        ntu_c=1.6,
        ntu_n=-0.6,
    ),
}


def get_preset(preset: str | os.PathLike[str] | TowerPreset) -> TowerPreset:
    """Resolve a preset name or a preset file (a str ending in .json or a PathLike: :func:`load_preset`),
    or pass a :class:`TowerPreset` through."""
    if isinstance(preset, TowerPreset):
        return preset
    if isinstance(preset, os.PathLike) or (isinstance(preset, str) and preset.lower().endswith(PRESET_FILE_SUFFIX)):
        return load_preset(preset)
    if isinstance(preset, str) and preset in PRESETS:
        return PRESETS[preset]
    raise ValueError(f"preset must be one of {sorted(PRESETS)}, a preset file (.json) or a TowerPreset, got {preset!r}")


# -- preset files: a tower's constants as JSON (e.g. a calibration's result) ----------------------

PRESET_FILE_SUFFIX = ".json"
_TEXT_FIELDS = ("name", "airflow_model", "heat_rejection")
_LATER_FIELDS = ("fan2_flow_ratio", "load_scale", "load_offset_w")
"""Fields a preset file may lack (they take their defaults): files written before the fields existed."""


def preset_to_fields(preset: TowerPreset) -> dict[str, Any]:
    """A preset as a JSON-ready dict: ``dataclasses.asdict`` with tuples as lists (inverse: :func:`preset_from_fields`)."""
    return {key: list(value) if isinstance(value, tuple) else value for key, value in dataclasses.asdict(preset).items()}


def _field_value(name: str, value: Any, source: str) -> Any:
    """``value`` of field ``name`` as TowerPreset takes it; ValueError naming ``source`` and the field if its type is wrong."""
    def real(item: Any) -> bool:
        return isinstance(item, numbers.Real) and not isinstance(item, bool) and math.isfinite(item)

    if name in _TEXT_FIELDS:
        if not isinstance(value, str):
            raise ValueError(f"{source}: field {name!r} must be a string, got {value!r}")
        return value
    if name == "n_fans":
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f"{source}: field 'n_fans' must be an int, got {value!r}")
        return int(value)
    if name == "fan_levels_kw":
        if not isinstance(value, (list, tuple)) or not all(real(item) for item in value):
            raise ValueError(f"{source}: field 'fan_levels_kw' must be a list of finite numbers [kW], got {value!r}")
        return tuple(float(item) for item in value)
    if not real(value):
        raise ValueError(f"{source}: field {name!r} must be a finite number, got {value!r}")
    return float(value)


def preset_from_fields(fields: Any, *, source: str = "preset fields", complete: bool = True) -> TowerPreset:
    """A :class:`TowerPreset` from :func:`preset_to_fields` output, checked field by field.

    ``complete``: every field must be present (a preset file), but for the later ones (:data:`_LATER_FIELDS`,
    default: identical cells and true loads); False lets absent fields take the dataclass defaults (metadata of older files). An unknown or missing field, a value of the
    wrong type or a non-physical one (``TowerPreset.__post_init__``) is a ValueError naming
    ``source`` and the field. Returns the shared ``PRESETS`` instance when the fields equal a named preset.
    """
    if not isinstance(fields, dict):
        raise ValueError(f"{source}: a preset must be a JSON object of TowerPreset fields, got {type(fields).__name__}")
    names = [field.name for field in dataclasses.fields(TowerPreset)]
    unknown = sorted(set(fields) - set(names))
    if unknown:
        raise ValueError(f"{source}: unknown preset fields {unknown}; a preset has {names}")
    missing = [name for name in names if name not in fields and name not in _LATER_FIELDS]
    required = [field.name for field in dataclasses.fields(TowerPreset) if field.default is dataclasses.MISSING]
    if missing and (complete or set(missing) & set(required)):
        raise ValueError(f"{source}: preset field(s) {missing if complete else sorted(set(missing) & set(required))} "
                         "missing")
    values = {name: _field_value(name, value, source) for name, value in fields.items()}
    try:
        preset = TowerPreset(**values)
    except ValueError as error:
        raise ValueError(f"{source}: {error}") from None
    return PRESETS[preset.name] if PRESETS.get(preset.name) == preset else preset


def _preset_path(path: str | os.PathLike[str]) -> Path:
    path = Path(path)
    if path.suffix.lower() != PRESET_FILE_SUFFIX:
        raise ValueError(f"{path}: a preset file must end in {PRESET_FILE_SUFFIX}")
    return path


def save_preset(preset: TowerPreset, path: str | os.PathLike[str]) -> Path:
    """Write ``preset`` as a JSON preset file (atomically); returns the path. :func:`load_preset` reads it."""
    if not isinstance(preset, TowerPreset):
        raise TypeError(f"preset must be a TowerPreset, got {type(preset).__name__}")
    path = _preset_path(path)
    text = json.dumps(preset_to_fields(preset), indent=2, allow_nan=False) + "\n"
    atomic_write({path: lambda temp: temp.write_text(text, encoding="utf-8")})
    return path


def load_preset(path: str | os.PathLike[str]) -> TowerPreset:
    """The :class:`TowerPreset` of a JSON preset file (every field present, each checked: :func:`preset_from_fields`)."""
    path = _preset_path(path)
    if not path.is_file():
        raise FileNotFoundError(f"preset file not found: {path}")
    try:
        fields = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{path}: not a JSON preset file: {error}") from None
    return preset_from_fields(fields, source=str(path))
