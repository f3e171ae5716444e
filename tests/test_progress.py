"""train-agent's progress: SB3's bar on a terminal, plain lines elsewhere (agents/progress.py)."""

from __future__ import annotations

import io
from types import SimpleNamespace

import pytest
from stable_baselines3.common.callbacks import ProgressBarCallback

from agents.progress import ProgressLines, progress_callback


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_terminal_gets_the_bar_and_anything_else_lines():
    assert isinstance(progress_callback(True, _Terminal()), ProgressBarCallback)
    assert isinstance(progress_callback(True, io.StringIO()), ProgressLines)
    assert progress_callback(False, _Terminal()) is None


def test_lines_come_at_each_share_of_the_run_with_rate_and_eta():
    stream = io.StringIO()
    callback = ProgressLines(lines=5, stream=stream)
    # a second learn() call: the 1000 steps of the first are not this run's
    callback.model, callback.locals = SimpleNamespace(num_timesteps=1000), {"total_timesteps": 1100}
    callback._on_training_start()
    for _ in range(25):  # vector steps of 4 env steps
        callback.model.num_timesteps += 4
        assert callback._on_step()
    lines = stream.getvalue().splitlines()
    assert [line.split(" steps")[0] for line in lines] == ["20/100", "40/100", "60/100", "80/100", "100/100"]
    assert all("steps/s" in line and "elapsed 0:00:0" in line for line in lines)
    assert lines[-1].endswith("ETA 0:00:00") and "(100 %)" in lines[-1]


@pytest.mark.parametrize("lines", [0, -1, 2.5, True])
def test_a_bad_line_count_is_refused_by_name(lines):
    with pytest.raises(ValueError, match="lines must be a positive integer"):
        ProgressLines(lines=lines)
