"""Do the calibration's standard errors cover the truth? Issue 38's target over seeds of the clean and the faulty plant.

    python scripts/calibration_coverage.py --work runs/coverage --seeds 1,2,4,5,6

Per seed and plant (``synthetic-plant --faults none`` and ``--faults default``): ``synthetic-plant``,
``import-log`` and ``calibrate`` with docs/real_plant's settings (``real_plant.CALIBRATE``: the nameplate, ``--exclude
auto --heat-rejection auto --fit-load auto --sensor-lag lag --loss soft_l1``), then each fitted field against the
plant's truth (:func:`real_plant.calibration_vs_truth`, the load meter against :func:`real_plant.truth_preset`'s, the
sensor's lag against :func:`real_plant.truth_values`'): its error in
standard errors, and whether it lies within 2 of them.
The target: at least 90 % of the identifiable fields with a truth equivalent within 2 standard errors, over the seeds
of each plant.
The flags of ``--exclude auto`` are scored too (:func:`real_plant.flag_summary`: the fault days flagged, and the clean
days), per seed and summed over the seeds of each plant, against issue 38's targets (:data:`real_plant.FLAG_TARGETS`).

The work directory holds each plant's data and calibration (``--resume`` keeps those done); ``coverage.json`` and
``coverage.csv`` there get the table and the shares.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
from real_plant import (CALIBRATE, FLAG_TARGETS, calibration_vs_truth, flag_summary, run, truth_preset,  # noqa: E402
                        truth_values, with_truth)

from coolingtower_env.data.format import load_dataset  # noqa: E402
from coolingtower_env.plant.faults import fault_days  # noqa: E402
from coolingtower_env.tower.presets import PRESETS, TowerPreset  # noqa: E402
from coolingtower_env.utils.files import atomic_write_text  # noqa: E402

PLANTS = {"clean": "none", "faulty": "default"}
"""Plant label -> synthetic-plant --faults."""
COVERAGE_TARGET = 0.90
"""Issue 38: at least this share of the identifiable fields with a truth within 2 standard errors of it."""
STANDARD_ERRORS = 2.0


def calibrated(directory: Path, seed: int, faults: str, resume: bool) -> dict:
    """The calibration.json of one plant, running synthetic-plant, import-log and calibrate unless resumed."""
    report = directory / "calibration" / "calibration.json"
    if not (resume and report.exists()):
        plant_dir = directory / "plant"
        run("synthetic-plant", "--out", str(plant_dir), "--seed", str(seed), "--faults", faults)
        run("import-log", str(plant_dir / "plant_log.csv"), "--map", str(plant_dir / "plant_map.toml"), "--out",
            str(directory / "plant.parquet"))
        run("calibrate", "--data", str(directory / "plant.parquet"), *CALIBRATE, "--out", str(directory / "calibration"))
    return json.loads(report.read_text(encoding="utf-8"))


def against_truth(fitted: dict[str, dict], plant: str, seed: int, truth: TowerPreset = PRESETS["synthetic_plant"],
                  design_load_w: float | None = None, values: dict[str, float] | None = None) -> pd.DataFrame:
    """:func:`real_plant.calibration_vs_truth` of a calibration.json's ``fitted`` against ``truth`` (the load meter's
    offset relative to ``design_load_w``, the truths ``values`` holds beside the preset's), with each field's error in
    standard errors (NaN without one) and whether it lies within :data:`STANDARD_ERRORS` of them."""
    table = calibration_vs_truth(fitted, truth, design_load_w, values).assign(plant=plant, seed=seed)
    table["errors_in_std"] = (table["calibrated"] - table["true"]) / table["std_error"].astype(float)
    table["within_2_std"] = table["errors_in_std"].abs() <= STANDARD_ERRORS
    return table


def shares(table: pd.DataFrame) -> dict[str, dict]:
    """Per plant, over its identifiable fields that have a truth equivalent (the target's "where one exists"): how
    many, how many within 2 standard errors (and the share, None when there is none), and how many within 10 % of
    the truth; how many identifiable fields have no truth equivalent; and the same count over every field with a
    standard error and a truth, identifiable or not (``fitted``, ``fitted_within_2_std``): where few fields are
    identifiable, whether the errors of the rest are honest too."""
    out = {}
    for plant, rows in table.groupby("plant", sort=False):
        part = with_truth(rows)
        fitted = rows[rows["errors_in_std"].notna()]
        out[plant] = {"identifiable": int(len(part)), "within_2_std": int(part["within_2_std"].sum()),
                      "share": float(part["within_2_std"].mean()) if len(part) else None,
                      "within_10_percent": int(part["within_10_percent"].sum()),
                      "identifiable_without_truth": int(rows["identifiable"].astype(bool).sum() - len(part)),
                      "fitted": int(len(fitted)), "fitted_within_2_std": int(fitted["within_2_std"].sum())}
    return out


def flag_totals(flags: dict[str, dict]) -> dict[str, dict]:
    """Per plant, :func:`real_plant.flag_summary`'s counts summed over its seeds (``flags``: "plant seed" -> summary),
    with the shares of fault and of clean days flagged (None without such days)."""
    out: dict[str, dict] = {}
    for label, summary in flags.items():
        total = out.setdefault(label.split()[0], dict.fromkeys(("fault_days", "fault_days_flagged", "clean_days",
                                                                 "clean_days_flagged"), 0))
        for key in total:
            total[key] += summary[key]
    for total in out.values():
        total["fault_share"] = total["fault_days_flagged"] / total["fault_days"] if total["fault_days"] else None
        total["clean_share"] = total["clean_days_flagged"] / total["clean_days"] if total["clean_days"] else None
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("runs/coverage"), help="data and calibrations")
    parser.add_argument("--seeds", default="1,2,4,5,6", help="synthetic-plant seeds (docs/real_plant has 0 and 3)")
    parser.add_argument("--resume", action="store_true", help="keep the plants already calibrated")
    args = parser.parse_args()
    seeds = [int(seed) for seed in args.seeds.split(",")]
    tables, flags = [], {}
    for seed in seeds:
        for plant, faults in PLANTS.items():
            began = time.perf_counter()
            directory = args.work / f"{plant}{seed}"
            report = calibrated(directory, seed, faults, args.resume)
            truth_log = load_dataset(directory / "plant" / "truth.parquet")
            truth = truth_preset(truth_log)
            tables.append(against_truth(report["fitted"], plant, seed, truth, report["nameplate"]["design_load_w"],
                                        truth_values(truth_log, "sensor_delay_min" in report["fitted"])))
            flags[f"{plant} {seed}"] = flag_summary(report["residual_days"], fault_days(truth_log))
            print(f"{plant} seed {seed}: {time.perf_counter() - began:.0f} s", flush=True)
    table = pd.concat(tables, ignore_index=True)
    by_plant = shares(table)
    flag_shares = flag_totals(flags)
    result = {"seeds": seeds, "target": COVERAGE_TARGET, "shares": by_plant, "flag_targets": FLAG_TARGETS,
              "flags": flags, "flag_shares": flag_shares,
              "rows": json.loads(table.to_json(orient="records"))}
    atomic_write_text(args.work / "coverage.json", json.dumps(result, indent=2) + "\n")
    atomic_write_text(args.work / "coverage.csv", table.to_csv(index=False))
    print(table[["plant", "seed", "field", "calibrated", "std_error", "true", "errors_in_std", "identifiable"]]
          .to_string(index=False, float_format=lambda value: f"{value:.4g}"))
    for plant, share in by_plant.items():
        print(f"{plant}: {share['within_2_std']} of {share['identifiable']} identifiable fields with a truth within 2 "
              f"standard errors (target >= {COVERAGE_TARGET:.0%}), {share['within_10_percent']} within 10 %; "
              f"{share['identifiable_without_truth']} identifiable without one; of every field with a standard error "
              f"and a truth, {share['fitted_within_2_std']} of {share['fitted']} within 2 of them")
    for label, summary in flags.items():
        print(f"flags, {label}: {summary['fault_days_flagged']} of {summary['fault_days']} fault days "
              f"(missed {', '.join(summary['missed_fault_days']) or 'none'}), {summary['clean_days_flagged']} of "
              f"{summary['clean_days']} clean days ({', '.join(summary['flagged_clean_days']) or 'none'})")
    for plant, total in flag_shares.items():
        fault = "no fault days" if total["fault_share"] is None else (
            f"{total['fault_days_flagged']} of {total['fault_days']} fault days ({total['fault_share']:.0%}, target >= "
            f"{FLAG_TARGETS['fault_days_flagged']:.0%})")
        print(f"flags, {plant}: {fault}, {total['clean_days_flagged']} of {total['clean_days']} clean days "
              f"({total['clean_share']:.1%}, target <= {FLAG_TARGETS['clean_days_flagged']:.0%})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
