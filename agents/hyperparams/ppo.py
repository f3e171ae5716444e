"""rl-zoo3 config of PPO for the cooling-tower envs: ``-conf agents.hyperparams.ppo``."""

from agents.rl import zoo_hyperparams

hyperparams = zoo_hyperparams("ppo")
