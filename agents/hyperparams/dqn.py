"""rl-zoo3 config of DQN for the cooling-tower envs: ``-conf agents.hyperparams.dqn``."""

from agents.rl import zoo_hyperparams

hyperparams = zoo_hyperparams("dqn")
