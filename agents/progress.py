"""Training progress: SB3's progress bar on a terminal, one line per share of the steps elsewhere.

A bar redraws itself with carriage returns, which a log file or a CI console keeps as one long
line or as thousands; there :class:`ProgressLines` prints a plain line every ``1/lines`` of the run
instead, with the same facts (steps done, steps/s, ETA).
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from stable_baselines3.common.callbacks import BaseCallback, ProgressBarCallback

__all__ = ["ProgressLines", "progress_callback"]


def _clock(seconds: float) -> str:
    """``seconds`` as h:mm:ss."""
    minutes, second = divmod(round(seconds), 60)
    hours, minute = divmod(minutes, 60)
    return f"{hours}:{minute:02d}:{second:02d}"


class ProgressLines(BaseCallback):
    """Print ``steps done/total (share), steps/s, elapsed, ETA`` ``lines`` times over a run, to ``stream``."""

    def __init__(self, lines: int = 20, stream: TextIO | None = None) -> None:
        super().__init__()
        if not isinstance(lines, int) or isinstance(lines, bool) or lines < 1:
            raise ValueError(f"lines must be a positive integer, got {lines!r}")
        self.lines = lines
        self.stream = stream
        self._total = 0
        self._first = 0
        self._next = 0
        self._began = 0.0

    def _on_training_start(self) -> None:
        self._first = self.model.num_timesteps  # steps of an earlier learn() call are not this run's
        self._total = self.locals["total_timesteps"] - self._first
        self._next = 1
        self._began = time.perf_counter()

    def _on_step(self) -> bool:
        done = self.model.num_timesteps - self._first
        if done * self.lines >= self._next * self._total:
            self._print(done)
            self._next = done * self.lines // self._total + 1  # a vector step may cross several marks
        return True

    def _print(self, done: int) -> None:
        elapsed = time.perf_counter() - self._began
        rate = done / elapsed if elapsed > 0 else float("inf")
        eta = (self._total - done) / rate if done < self._total and rate > 0 else 0.0
        print(f"{done:,}/{self._total:,} steps ({100 * done / self._total:.0f} %), {rate:,.0f} steps/s, "
              f"elapsed {_clock(elapsed)}, ETA {_clock(eta)}", file=self.stream or sys.stdout, flush=True)


def progress_callback(enabled: bool, stream: TextIO | None = None) -> BaseCallback | None:
    """SB3's progress bar (tqdm + rich: steps, steps/s, ETA) if ``stream`` (default stdout) is a terminal,
    else :class:`ProgressLines`; None when not ``enabled``."""
    if not enabled:
        return None
    stream = stream or sys.stdout
    return ProgressBarCallback() if stream.isatty() else ProgressLines(stream=stream)
