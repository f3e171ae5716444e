"""rl-zoo3 config of TD3 for the cooling-tower envs: ``-conf agents.hyperparams.td3``."""

from agents.rl import zoo_hyperparams

hyperparams = zoo_hyperparams("td3")
