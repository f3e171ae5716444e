"""How well the surrogate env stands in for the truth, in one place:

- :mod:`agents.fidelity.open_loop`: one action sequence replayed on both envs (``evaluate-surrogate``):
  T_b, SoC and RoC errors and reward/KPI differences;
- :mod:`agents.fidelity.closed_loop`: every controller reacting to the env it runs on (``closed-loop``):
  per-day cost, reward and violation differences, rankings, worst days.
"""
