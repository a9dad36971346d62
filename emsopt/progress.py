"""Progress of long runs on a terminal: one line on stderr, redrawn in place.

The methods that can run for minutes (``dp``, ``dp_receding``, ``nlp``, ``mpc``) take an option
``progress``: ``"auto"`` (default) draws the line only where stderr is a terminal, so scripts,
notebooks' logs, CI and Dask workers stay quiet; ``True`` always draws it, ``False`` never.
The line is redrawn at most every 0.2 s, and ends with a newline when the run is done.
"""

from __future__ import annotations

import sys
import time

from .errors import InvalidParameterError

PROGRESS_VALUES = ("auto", True, False)
REDRAW_S = 0.2  # the line is redrawn at most this often (and at the end)


def resolve(value, stream=None) -> bool:
    """Whether to draw: ``value`` True or False as given, "auto" where ``stream`` (stderr by
    default) is a terminal.

    Parameters
    ----------
    value : {"auto", True, False}
        The ``progress`` option of a method.
    stream : file-like, optional
        Where the line would go (default ``sys.stderr``).

    Returns
    -------
    bool
        True where the progress line is drawn.

    Raises
    ------
    InvalidParameterError
        For any other value.
    """
    if isinstance(value, bool):
        return value
    if value == "auto":
        stream = sys.stderr if stream is None else stream
        isatty = getattr(stream, "isatty", None)
        try:
            return bool(isatty()) if callable(isatty) else False
        except (ValueError, OSError):  # a closed stream
            return False
    raise InvalidParameterError(f"progress={value!r}; valid: 'auto', True or False")


class Progress:
    """A one-line progress bar (``total`` known) or counter (``total`` None) on stderr.

    Parameters
    ----------
    total : int or None
        Steps of the run (stages, passes); None for a counter without an end known in advance
        (IPOPT's iterations).
    label : str
        What runs, printed first on the line ("dp pass 1 (201 points)").
    on : {"auto", True, False}
        See :func:`resolve`.
    stream : file-like, optional
        Default ``sys.stderr``.
    """

    def __init__(self, total: int | None, label: str, on="auto", stream=None):
        self.stream = sys.stderr if stream is None else stream
        self.total, self.label, self.on = total, label, resolve(on, self.stream)
        self.t0 = time.perf_counter()
        self._drawn: float | None = None  # when the line was last drawn
        self._last: tuple | None = None  # (done, note) of the last update
        self._closed = False

    def update(self, done: int, note: str = "") -> None:
        """Redraw the line after ``done`` steps (at most every REDRAW_S, always at the end).

        Parameters
        ----------
        done : int
            Steps done so far.
        note : str, optional
            A short text after the bar (the objective of an iteration, ...).
        """
        if not self.on or self._closed:
            return
        self._last = (done, note)
        now = time.perf_counter()
        finished = self.total is not None and done >= self.total
        if not finished and self._drawn is not None and now - self._drawn < REDRAW_S:
            return
        self._draw(now)
        if finished:
            self.close()

    def _draw(self, now: float) -> None:
        done, note = self._last
        self._drawn = now
        elapsed = now - self.t0
        if self.total is None:
            line = f"\r{self.label}: {done} {note} {elapsed:6.1f} s"
        else:
            frac = done / max(self.total, 1)
            bar = "#" * int(30 * min(frac, 1.0))
            line = f"\r{self.label} [{bar:<30}] {frac * 100:5.1f} % {note}{elapsed:6.1f} s"
        self.stream.write(line)
        self.stream.flush()

    def close(self) -> None:
        """Draw the last state and end the line (a newline), once; nothing when off or when
        nothing was reported."""
        if self.on and not self._closed and self._last is not None:
            self._draw(time.perf_counter())
            self.stream.write("\n")
            self.stream.flush()
        self._closed = True
