"""Logging that only rank 0 prints, and a progress bar for long runs."""
from __future__ import annotations

import logging
import sys
import time

__all__ = ["get_logger", "ProgressBar", "comm_rank", "quiet_compiler_logs"]


def comm_rank() -> int:
    """This process's MPI rank, without importing mpi4py when MPI is not running."""
    if "mpi4py" not in sys.modules:
        import os
        for var in ("OMPI_COMM_WORLD_RANK", "PMI_RANK"):
            if var in os.environ:
                return int(os.environ[var])
        return 0
    from mpi4py import MPI
    return MPI.COMM_WORLD.rank


class _RankZeroFilter(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:  # noqa: A003
        return comm_rank() == 0


def get_logger(name: str = "fdfem") -> logging.Logger:
    """The package logger: messages from rank 0 only, to stderr."""
    logger = logging.getLogger(name)
    root = logging.getLogger("fdfem")
    if not root.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("fdfem: %(message)s"))
        handler.addFilter(_RankZeroFilter())
        root.addHandler(handler)
        root.setLevel(logging.INFO)
        root.propagate = False
    return logger


class ProgressBar:
    """A one-line progress bar with simulated time and ETA, shown by rank 0 on a terminal
    (or always, if ``force``); elsewhere it logs a line every 10 %."""

    def __init__(self, t_end: float, label: str = "", width: int = 30,
                 stream=sys.stderr, enabled: bool = True) -> None:
        self.t_end = t_end
        self.label = label
        self.width = width
        self.stream = stream
        self.enabled = enabled and comm_rank() == 0
        self.tty = hasattr(stream, "isatty") and stream.isatty()
        self.start = time.perf_counter()
        self._last_decile = -1
        self._last_draw = 0.0

    def update(self, t: float, extra: str = "") -> None:
        if not self.enabled:
            return
        frac = min(max(t / self.t_end, 0.0), 1.0) if self.t_end > 0 else 1.0
        elapsed = time.perf_counter() - self.start
        eta = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
        text = (f"{self.label} t={t:.4g}/{self.t_end:.4g} {100 * frac:5.1f}% "
                f"elapsed {elapsed:.0f}s eta {eta:.0f}s {extra}")
        if self.tty:
            now = time.perf_counter()
            if now - self._last_draw < 0.2 and frac < 1:
                return
            self._last_draw = now
            n = int(self.width * frac)
            self.stream.write("\r[" + "#" * n + "." * (self.width - n) + "] " + text)
            self.stream.flush()
        else:
            decile = int(10 * frac)
            if decile > self._last_decile:
                self._last_decile = decile
                self.stream.write(text + "\n")
                self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def quiet_compiler_logs() -> None:
    """Silence the INFO lines of the form compiler's C build (setuptools logs to the
    root logger) for command-line runs; fdfem's own logger is unaffected."""
    root = logging.getLogger()
    root.setLevel(logging.WARNING)
    # distutils' set_threshold lowers the root level again for every C build, so the
    # handler (which ffcx's basicConfig would otherwise add at level NOTSET) filters too
    if not root.handlers:
        root.addHandler(logging.StreamHandler(sys.stderr))
    for handler in root.handlers:
        handler.setLevel(logging.WARNING)
    for name in ("ffcx", "UFL", "dijitso", "setuptools", "distutils"):
        logging.getLogger(name).setLevel(logging.WARNING)
