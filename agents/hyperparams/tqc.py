"""rl-zoo3 config of TQC for the cooling-tower envs: ``-conf agents.hyperparams.tqc``."""

from agents.rl import zoo_hyperparams

hyperparams = zoo_hyperparams("tqc")
