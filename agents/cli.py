"""The ``coolingtower`` command line.

    coolingtower simulate --schedule paper --days 365 --seed 0 --out data/paper_2017.parquet
    coolingtower evaluate --baseline thermostat,constant-mid --start 2017-07-01 --days 7 --out runs/demo
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path


def _simulate(args: argparse.Namespace) -> int:
    from coolingtower_env.datagen import generate_dataset, save_dataset

    began = time.perf_counter()
    frame = generate_dataset(schedule=args.schedule, days=args.days, seed=args.seed, preset=args.preset,
                             weather=args.weather, start=args.start, noise_std_k=args.noise_std_k)
    simulated = time.perf_counter() - began
    path = save_dataset(frame, args.out)
    temp = frame["basin_temp_c"]
    print(f"wrote {len(frame):,} minutes ({args.schedule} schedule, preset {args.preset}, seed {args.seed}) "
          f"to {path}")
    print(f"basin temperature {temp.min():.2f} .. {temp.max():.2f} °C (mean {temp.mean():.2f}); "
          f"simulated in {simulated:.2f} s, total {time.perf_counter() - began:.2f} s")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from agents.baselines import baseline_names
    from agents.evaluation import evaluate_baselines
    from agents.kpi import kpi_table

    names = [name.strip() for name in args.baseline.split(",") if name.strip()]
    unknown = sorted(set(names) - set(baseline_names()))
    if unknown:
        raise SystemExit(f"error: --baseline: unknown {unknown}; known: {', '.join(baseline_names())}")
    if "constant-mid" not in names:
        names.append("constant-mid")  # the reference of every KPI ratio
    env_kwargs = {"preset": args.preset, "reward": args.reward}
    if args.weather:
        env_kwargs["weather"] = args.weather
    if args.price is not None:
        env_kwargs["price"] = _price_argument(args.price)
    results = evaluate_baselines(names, env_kwargs=env_kwargs, start=args.start, days=args.days,
                                 out_dir=args.out)
    print(f"{args.days:g} days from {args.start}, preset {args.preset}, reward {args.reward}")
    print(kpi_table(results))
    if args.out:
        print(f"wrote KPIs, per-step CSVs and figures to {Path(args.out).resolve()}")
    return 0


def _price_argument(value: str):
    """--price: a number is a constant EUR/MWh, anything else a CSV path."""
    try:
        return float(value)
    except ValueError:
        return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="coolingtower", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)

    simulate = commands.add_parser("simulate", help="generate minute data from the truth tower (Parquet or CSV)")
    simulate.add_argument("--schedule", choices=["paper", "rich"], default="paper",
                          help="fan schedule: paper levels held 1-3.75 days, or rich (continuous, 15 min-6 h)")
    simulate.add_argument("--days", type=float, default=365.0, help="length [days] (default 365)")
    simulate.add_argument("--seed", type=int, default=0)
    simulate.add_argument("--out", required=True, help="output file, .parquet or .csv")
    simulate.add_argument("--preset", default="paper", help="tower preset: paper or package")
    simulate.add_argument("--start", default="2017-01-01", help="first minute (date or datetime)")
    simulate.add_argument("--weather", default=None, help="TMY3/EPW/CSV weather file (default: Greensboro TMY3)")
    simulate.add_argument("--noise-std-k", type=float, default=0.05, help="sigma of the T_b noise [K]")
    simulate.set_defaults(handler=_simulate)

    evaluate = commands.add_parser("evaluate", help="run baselines on the truth env; print KPIs, save CSV and PNG")
    evaluate.add_argument("--baseline", default="thermostat",
                          help="comma-separated baseline names (constant-mid is always added as reference)")
    evaluate.add_argument("--start", default="2017-07-01", help="first day (date)")
    evaluate.add_argument("--days", type=float, default=7.0)
    evaluate.add_argument("--out", default=None, help="directory for kpis.csv, per-step CSVs and PNGs")
    evaluate.add_argument("--preset", default="paper")
    evaluate.add_argument("--reward", default="cost", choices=["cost", "fan_energy", "demand_response"])
    evaluate.add_argument("--price", default=None, help="constant EUR/MWh or a price CSV (default: time-of-use)")
    evaluate.add_argument("--weather", default=None)
    evaluate.set_defaults(handler=_evaluate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except (ValueError, TypeError, FileNotFoundError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
