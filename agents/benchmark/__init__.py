"""The agent benchmark, a package as the paper's study is (:mod:`surrogates.study`):

- :mod:`agents.benchmark.run`: the entries, the job grid, training and scoring, the resumable runner;
- :mod:`agents.benchmark.stats`: the scores against the best rule and the MPC, IQM and bootstrap CIs,
  the transfer statement (pure functions);
- :mod:`agents.benchmark.report`: report.md and the figures of a benchmark directory.

The runner's public names are re-exported here (``from agents.benchmark import run_benchmark``).
"""

from agents.benchmark.run import (
    ALGORITHMS,
    BASELINE_CONTROLLERS,
    CLIMATES,
    CURVE_POINTS,
    ENTRIES,
    FULL_CONFIG,
    QUICK_CONFIG,
    RESIDUAL_SUFFIX,
    RESULT_COLUMNS,
    BenchmarkConfig,
    BenchmarkJob,
    benchmark_jobs,
    compute_job,
    entry_algorithm,
    run_benchmark,
)

__all__ = ["ALGORITHMS", "BASELINE_CONTROLLERS", "CLIMATES", "CURVE_POINTS", "ENTRIES", "FULL_CONFIG",
           "QUICK_CONFIG", "RESIDUAL_SUFFIX", "RESULT_COLUMNS", "BenchmarkConfig", "BenchmarkJob",
           "benchmark_jobs", "compute_job", "entry_algorithm", "run_benchmark"]
