"""Benchmarks of the truth tower, each next to a reference measured in the same run.

    python scripts/bench.py            # full run (about a minute)
    python scripts/bench.py --quick    # fewer repetitions

Prints steps per second of CoolingTower-v0 (15-min control, 60 s RK4 physics) in a single
env and in the native vector env (1024 and 4096 envs, SAME_STEP autoreset as SB3 uses it), of
CoolingTowerSurrogate-v0 (single, 1024) next to the truth, the time to simulate a year of minutes,
the time to generate and write a year's dataset, and CartPole-v1 (single and its 64-env vector env) as the reference, with ratios and the
targets of the truth-env issue. Numba compilation is excluded (everything is warmed up first).

The two autoreset modes are compared over simulated days of 4096 envs, the episode ends included
(where the modes differ): SAME_STEP's 96 steps a day, the last resetting every sub-env, against
NEXT_STEP's 96 steps and its reset step; the two envs step in turn, so that a change of the
machine's load hits both. Target: NEXT_STEP within 5 % of SAME_STEP.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

import coolingtower_env  # noqa: F401  (registers the ids)
from coolingtower_env import load_weather, simulate
from coolingtower_env.datagen import generate_dataset, save_dataset
from coolingtower_env.files import atomic_write_text

TARGETS = {"single_env_steps_per_s": 20_000, "vector_4096_env_steps_per_s": 500_000, "year_simulation_s": 2.0,
           "dataset_year_s": 2.0, "surrogate_single_ms_per_minute": 0.1,
           "surrogate_vector_1024_env_minutes_per_s": 200_000, "next_step_vs_same_step_4096": 0.95}
LOWER_IS_BETTER = {"year_simulation_s", "dataset_year_s", "surrogate_single_ms_per_minute"}
MINUTES_PER_STEP = 15
STEPS_PER_DAY = 96
SAME_STEP = {"autoreset_mode": AutoresetMode.SAME_STEP}


def best_rate(run, repeats: int) -> float:
    """The best of ``repeats`` runs of ``run() -> (count, seconds)``, as count per second."""
    return max(count / seconds for count, seconds in (run() for _ in range(repeats)))


def single_env_rate(env_id: str, n_steps: int, repeats: int, **kwargs) -> float:
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(n_steps)]

    def run():
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        return n_steps, time.perf_counter() - start

    run()
    return best_rate(run, repeats)


def vector_env_rate(env_id: str, num_envs: int, n_steps: int, repeats: int, **kwargs) -> float:
    vector = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    vector.reset(seed=0)
    vector.action_space.seed(0)
    actions = [vector.action_space.sample() for _ in range(n_steps)]

    def run():
        start = time.perf_counter()
        for action in actions:
            vector.step(action)
        return n_steps * num_envs, time.perf_counter() - start

    run()
    return best_rate(run, repeats)


def autoreset_day_rates(num_envs: int, days: int) -> dict[AutoresetMode, float]:
    """Env-steps per second of the truth's vector env in SAME_STEP and in NEXT_STEP over ``days``
    simulated days per sub-env, the episode ends included (SAME_STEP's day is 96 steps, the last
    resetting every sub-env; NEXT_STEP's is 97, its reset step included). The two envs take their
    steps in turn, so that a change of the machine's load hits both alike."""
    steps_per_day = {AutoresetMode.SAME_STEP: STEPS_PER_DAY, AutoresetMode.NEXT_STEP: STEPS_PER_DAY + 1}
    envs = {mode: gym.make_vec("CoolingTower-v0", num_envs=num_envs, vectorization_mode="vector_entry_point",
                               autoreset_mode=mode) for mode in steps_per_day}
    for env in envs.values():
        env.reset(seed=0)
    space = envs[AutoresetMode.SAME_STEP].action_space
    space.seed(0)
    actions = [space.sample() for _ in range(STEPS_PER_DAY + 1)]
    seconds = dict.fromkeys(envs, 0.0)
    for day in range(days + 1):  # day 0 warms up
        for step, action in enumerate(actions):
            for mode, env in envs.items():
                if step < steps_per_day[mode]:
                    start = time.perf_counter()
                    env.step(action)
                    seconds[mode] += (time.perf_counter() - start) if day else 0.0
    return {mode: days * steps_per_day[mode] * num_envs / seconds[mode] for mode in envs}


def year_simulation_seconds(repeats: int) -> float:
    weather = load_weather()
    fans = np.random.default_rng(0).uniform(0.0, 250.0, (len(weather), 2))
    simulate(fans[:10], weather)
    timings = []
    for _ in range(repeats):
        start = time.perf_counter()
        simulate(fans, weather)
        timings.append(time.perf_counter() - start)
    return min(timings)


def dataset_year_seconds(repeats: int) -> float:
    """What ``coolingtower simulate --days 365`` does: generate the paper-schedule year and write Parquet."""
    with tempfile.TemporaryDirectory() as directory:
        path = Path(directory) / "year.parquet"
        generate_dataset(days=1)
        timings = []
        for _ in range(repeats):
            start = time.perf_counter()
            save_dataset(generate_dataset(schedule="paper", days=365, seed=0), path)
            timings.append(time.perf_counter() - start)
    return min(timings)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer steps and repetitions")
    parser.add_argument("--json", help="also write the results to this JSON file")
    parser.add_argument("--surrogate-model", default=None,
                        help="checkpoint for CoolingTowerSurrogate-v0 (default: the bundled PhyLSTM_WF)")
    args = parser.parse_args()
    surrogate = {"model_path": args.surrogate_model}
    repeats = 2 if args.quick else 5
    steps = 5_000 if args.quick else 20_000

    results = {
        "single_env_steps_per_s": single_env_rate("CoolingTower-v0", steps, repeats),
        "cartpole_single_steps_per_s": single_env_rate("CartPole-v1", steps, repeats),
        "vector_1024_env_steps_per_s": vector_env_rate("CoolingTower-v0", 1024, 20 if args.quick else 50, repeats,
                                                       **SAME_STEP),
        "vector_4096_env_steps_per_s": vector_env_rate("CoolingTower-v0", 4096, 10 if args.quick else 25, repeats,
                                                       **SAME_STEP),
        "cartpole_vector_64_env_steps_per_s": vector_env_rate("CartPole-v1", 64, steps // 10, repeats),
        "year_simulation_s": year_simulation_seconds(repeats),
        "dataset_year_s": dataset_year_seconds(repeats),
        "surrogate_single_steps_per_s": single_env_rate("CoolingTowerSurrogate-v0", steps // 4, repeats, **surrogate),
        "surrogate_vector_1024_env_steps_per_s": vector_env_rate("CoolingTowerSurrogate-v0", 1024,
                                                                 10 if args.quick else 25, repeats,
                                                                 **surrogate, **SAME_STEP),
    }
    day_rates = autoreset_day_rates(4096, days=repeats)
    results["vector_4096_day_same_step_env_steps_per_s"] = day_rates[AutoresetMode.SAME_STEP]
    results["vector_4096_day_next_step_env_steps_per_s"] = day_rates[AutoresetMode.NEXT_STEP]
    results["next_step_vs_same_step_4096"] = (results["vector_4096_day_next_step_env_steps_per_s"]
                                              / results["vector_4096_day_same_step_env_steps_per_s"])
    results["surrogate_single_ms_per_minute"] = 1000.0 / (results["surrogate_single_steps_per_s"] * MINUTES_PER_STEP)
    results["surrogate_vector_1024_env_minutes_per_s"] = results["surrogate_vector_1024_env_steps_per_s"] * MINUTES_PER_STEP
    results["physics_minutes_per_s_4096"] = results["vector_4096_env_steps_per_s"] * MINUTES_PER_STEP

    print(f"machine: {platform.processor() or platform.machine()}, python {platform.python_version()}")
    rows = [
        ("CoolingTower-v0 single env [steps/s]", "single_env_steps_per_s", "cartpole_single_steps_per_s"),
        ("CoolingTower vector 1024 [env-steps/s]", "vector_1024_env_steps_per_s", "cartpole_vector_64_env_steps_per_s"),
        ("CoolingTower vector 4096 [env-steps/s]", "vector_4096_env_steps_per_s", "cartpole_vector_64_env_steps_per_s"),
        ("Surrogate single env [steps/s]", "surrogate_single_steps_per_s", "single_env_steps_per_s"),
        ("Surrogate vector 1024 [env-steps/s]", "surrogate_vector_1024_env_steps_per_s",
         "vector_1024_env_steps_per_s"),
        ("CoolingTower vector 4096, a day, SAME_STEP", "vector_4096_day_same_step_env_steps_per_s", None),
        ("CoolingTower vector 4096, a day, NEXT_STEP", "vector_4096_day_next_step_env_steps_per_s",
         "vector_4096_day_same_step_env_steps_per_s"),
        ("CartPole-v1 single [steps/s]", "cartpole_single_steps_per_s", None),
        ("CartPole-v1 vector 64 [env-steps/s]", "cartpole_vector_64_env_steps_per_s", None),
    ]
    print(f"{'benchmark':44s} {'value':>14s} {'vs reference':>12s} {'target':>10s}")
    for label, key, reference in rows:
        ratio = f"{results[key] / results[reference]:.3f}x" if reference else ""
        target = f">= {TARGETS[key]:,}" if key in TARGETS else ""
        print(f"{label:44s} {results[key]:14,.0f} {ratio:>12s} {target:>10s}")
    print(f"{'year of minutes, one tower (simulate) [s]':44s} {results['year_simulation_s']:14.3f} "
          f"{'':>12s} {'<= 2.0':>10s}")
    print(f"{'year dataset generated + Parquet written [s]':44s} {results['dataset_year_s']:14.3f} "
          f"{'':>12s} {'<= 2.0':>10s}")
    print(f"{'surrogate single env [ms per simulated minute]':44s} {results['surrogate_single_ms_per_minute']:14.4f} "
          f"{'':>12s} {'<= 0.1':>10s}")
    print(f"{'surrogate vector 1024 [env-minutes/s]':44s} {results['surrogate_vector_1024_env_minutes_per_s']:14,.0f} "
          f"{'':>12s} {'>= 200,000':>10s}")
    print(f"{'NEXT_STEP / SAME_STEP rate, 4096 envs, a day':44s} {results['next_step_vs_same_step_4096']:14.3f} "
          f"{'':>12s} {'>= 0.95':>10s}")
    print("references: CoolingTower rows vs CartPole-v1 (single) or its 64-env vector env; surrogate rows vs "
          "the truth's same configuration; NEXT_STEP vs SAME_STEP")
    met = {key: (results[key] <= target if key in LOWER_IS_BETTER else results[key] >= target)
           for key, target in TARGETS.items()}
    print("targets met: " + ", ".join(f"{key}={'yes' if ok else 'NO'}" for key, ok in met.items()))
    if args.json:
        atomic_write_text(args.json, json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
