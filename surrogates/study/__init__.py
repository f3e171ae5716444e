"""The paper's reproduction (Lahariya et al. 2022, §V-C), apart from the model library.

- :mod:`surrogates.study.grid`: the walk-forward job grid, its budgets and the resumable runner;
- :mod:`surrogates.study.stats`: the statistics behind the paper's claims (pure functions);
- :mod:`surrogates.study.report`: figures, tables and the claims table of a study directory.

The runner's public names are re-exported here (``from surrogates.study import run_study``).
"""

from surrogates.study.grid import (
    FREE_RUN_ADAM_ITERATIONS,
    FULL_CONFIG,
    MODELS,
    QUICK_CONFIG,
    StudyJob,
    combine_studies,
    compute_job,
    fold_rows,
    job_path,
    lbfgs_ladder,
    run_job,
    run_study,
    study_days,
    study_jobs,
)

__all__ = ["FREE_RUN_ADAM_ITERATIONS", "FULL_CONFIG", "MODELS", "QUICK_CONFIG", "StudyJob", "combine_studies",
           "compute_job", "fold_rows", "job_path", "lbfgs_ladder", "run_job", "run_study", "study_days", "study_jobs"]
