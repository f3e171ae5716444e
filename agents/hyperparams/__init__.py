"""rl-zoo3 hyper-parameter configs of the cooling-tower envs, one module per algorithm, and the tuned sets.

``rl_zoo3 train --algo ppo --env CoolingTower-v0 --gym-packages coolingtower_env -conf agents.hyperparams.ppo``
reads the module's ``hyperparams`` dict ``{env_id: config}``; the configs are
:data:`agents.rl.DEFAULT_HYPERPARAMS` (the defaults of ``coolingtower train-agent``: the set of
``tuned.json``, the best trial of the tuning study in docs/agents/tuning)
plus the per-env [-1, 1] action rescaling, VecNormalize and the excluded evaluation and validation days
(:func:`agents.rl.zoo_hyperparams`), so both trainers start from the same settings.
"""
