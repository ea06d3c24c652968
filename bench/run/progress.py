"""Progress of a grid: a tqdm bar on a terminal, plain lines otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Counts steps (experiment-steps), experiments and cells; shows steps/s and ETA."""

    def __init__(self, total_steps: int, total_cells: int, total_experiments: int,
                 mode: str = "auto", stream: TextIO | None = None,
                 line_every: float = 10.0) -> None:
        self.stream = stream or sys.stderr
        if mode == "auto":
            mode = "bar" if self.stream.isatty() else "lines"
        self.mode = mode
        self.total_steps = max(total_steps, 1)
        self.total_cells = total_cells
        self.total_experiments = total_experiments
        self.steps = 0
        self.cells = 0
        self.experiments = 0
        self.start = time.monotonic()
        self._last_line = self.start
        self._line_every = line_every
        self._bar = None
        if mode == "bar":
            from tqdm import tqdm
            self._bar = tqdm(total=self.total_steps, unit="step", unit_scale=True,
                             file=self.stream, dynamic_ncols=True, smoothing=0.1)
            self._bar.set_postfix_str(self._postfix())

    def _postfix(self) -> str:
        return (f"cells {self.cells}/{self.total_cells}, "
                f"experiments {self.experiments}/{self.total_experiments}")

    def advance(self, steps: int) -> None:
        self.steps += steps
        if self._bar is not None:
            self._bar.update(steps)
        elif self.mode == "lines":
            now = time.monotonic()
            if now - self._last_line >= self._line_every:
                self._last_line = now
                self._line()

    def finish_job(self, experiments: int, cell_done: bool) -> None:
        self.experiments += experiments
        self.cells += int(cell_done)
        if self._bar is not None:
            self._bar.set_postfix_str(self._postfix())
        elif self.mode == "lines":
            self._line()

    def note(self, text: str) -> None:
        """One line on the stream, above the bar if there is one."""
        if self._bar is not None:
            self._bar.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def _line(self) -> None:
        elapsed = time.monotonic() - self.start
        rate = self.steps / elapsed if elapsed > 0 else 0.0
        left = (self.total_steps - self.steps) / rate if rate > 0 else float("nan")
        pct = 100.0 * self.steps / self.total_steps
        print(f"progress: {pct:5.1f}% {self._postfix()}, {rate:,.0f} steps/s, "
              f"ETA {left:,.0f} s", file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
