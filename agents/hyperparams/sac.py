"""rl-zoo3 config of SAC for the cooling-tower envs: ``-conf agents.hyperparams.sac``."""

from agents.rl import zoo_hyperparams

hyperparams = zoo_hyperparams("sac")
