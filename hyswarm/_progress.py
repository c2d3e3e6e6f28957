"""Progress on a terminal for the long commands (``validate``, ``prove``, ``campaign --falsify``).

One persistent bar counts the stages (its description names the running stage); a stage
with a known amount of work adds a transient inner bar (obligations, perturbed runs,
simulations).  Everything goes to standard error, and only when *both* standard output
and standard error are terminals and the JSON does not go to standard output
(``--json -``): a pipe, a CI log or a redirected file gets no progress at all, so the
command's output stays machine-readable.  :func:`enabled` is that rule; :class:`Progress`
does nothing when it is off.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import IO, Any

__all__ = ["NULL", "Progress", "enabled"]


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):  # closed or not a file
        return False


def enabled(
    *,
    json: Any = None,
    no_progress: bool = False,
    stdout: IO[str] | None = None,
    stderr: IO[str] | None = None,
) -> bool:
    """Whether to show progress: stdout and stderr are terminals, ``--json`` is not ``-``.

    ``stdout``/``stderr`` default to :data:`sys.stdout`/:data:`sys.stderr` (passed in tests).
    """
    if no_progress or (json is not None and str(json) == "-"):
        return False
    out = sys.stdout if stdout is None else stdout
    err = sys.stderr if stderr is None else stderr
    return _isatty(out) and _isatty(err)


class _NullBar:
    """The inner bar of a silent stage: accepts the calls, shows nothing."""

    def update(self, n: float = 1) -> None:
        pass

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def close(self) -> None:
        pass


class Progress:
    """A stage counter with an inner bar per stage (see the module docstring).

    Parameters
    ----------
    command : str
        Shown before the stage name (``validate``).
    stages : sequence of str
        The stage names, in order (the count is the outer bar's total).
    on : bool, keyword-only
        Whether to show anything (use :func:`enabled`).
    stream : file, keyword-only
        Where to draw (default standard error).
    """

    def __init__(
        self, command: str, stages: Sequence[str], *, on: bool, stream: IO[str] | None = None
    ) -> None:
        self.command = command
        self.stages = list(stages)
        self.on = on
        self.stream = sys.stderr if stream is None else stream
        self._done = 0
        self._bar: Any = None
        if on:
            from tqdm import tqdm

            self._bar = tqdm(
                total=len(self.stages), desc=command, unit="stage", file=self.stream,
                dynamic_ncols=True, leave=True,
                bar_format="{desc} |{bar}| {n_fmt}/{total_fmt} stages [{elapsed}]",
            )  # fmt: skip

    @contextmanager
    def stage(self, name: str, total: float | None = None, unit: str = "it") -> Iterator[Any]:
        """Run one stage: the outer bar names it; an inner bar of ``total`` ``unit`` if given."""
        if not self.on:
            yield _NullBar()
            return
        from tqdm import tqdm

        k = self.stages.index(name) + 1 if name in self.stages else self._done + 1
        self._bar.set_description_str(f"{self.command} [{k}/{len(self.stages)}] {name}")
        inner: Any = _NullBar()
        if total is not None and total > 0:
            inner = tqdm(total=total, desc=f"  {name}", unit=unit, file=self.stream, leave=False,
                         dynamic_ncols=True, position=1)  # fmt: skip
        try:
            yield inner
        finally:
            inner.close()
            self._done += 1
            self._bar.update(1)

    def close(self, final: str | None = None) -> None:
        """End the display; ``final`` replaces the stage name on the finished bar."""
        if self._bar is not None:
            if final:
                self._bar.set_description_str(f"{self.command}: {final}")
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


NULL = Progress("", (), on=False)
"""A silent progress (the default of library calls)."""
