"""Atomic file writes: a reader never sees a half-written output.

``--json -`` means standard output in every subcommand: :func:`json_to_stdout` (entered by the
CLI's dispatcher) sends the human-readable text to standard error while the subcommand runs,
and :func:`write_json` writes ``-`` to the real standard output, so stdout is pure JSON.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp creates 0600; give the file the mode a plain open() would (0666 & ~umask)
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def _default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if hasattr(obj, "to_dict"):
        return obj.to_dict()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def to_json(obj: Any) -> str:
    """JSON text with numpy arrays/scalars converted; non-finite floats become null."""
    return json.dumps(_sanitize(obj), indent=2, default=_default, allow_nan=False)


def _sanitize(obj: Any) -> Any:
    import math

    import numpy as np

    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, dict):
        return {str(k): _sanitize(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_sanitize(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _sanitize(obj.tolist())
    if isinstance(obj, np.integer | np.bool_):
        return obj.item()
    return obj


_JSON_STREAMS: list[TextIO] = []
"""The real standard output while :func:`json_to_stdout` sends ``sys.stdout`` to stderr."""


@contextlib.contextmanager
def json_to_stdout(path: Any) -> Iterator[None]:
    """When ``path`` is ``-``: ``sys.stdout`` is standard error inside the block and
    :func:`write_json` to ``-`` writes to the real standard output.  Otherwise nothing."""
    if path is None or str(path) != "-":
        yield
        return
    _JSON_STREAMS.append(sys.stdout)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        _JSON_STREAMS.pop()


def write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """JSON of ``obj`` to ``path`` atomically; ``-`` is standard output (module docstring)."""
    text = to_json(obj) + "\n"
    if str(path) == "-":
        out = _JSON_STREAMS[-1] if _JSON_STREAMS else sys.stdout
        out.write(text)
        out.flush()
        return
    atomic_write_text(path, text)


def check_output_path(
    path: str | os.PathLike[str],
    option: str,
    *,
    inputs: tuple[str | os.PathLike[str], ...] = (),
    directory: bool = False,
) -> None:
    """Check, before any work, that ``path`` can be written; raise a ConfigError naming ``option``.

    A file output must not be an existing directory, must not be one of ``inputs``, and the
    nearest existing folder on its way must accept a new file (probed by creating and removing
    a temporary file, since permission bits lie for root and for ``/proc``).  A directory
    output (``directory=True``) must not be an existing file.  ``-`` (standard output) passes.
    Nothing is left behind: missing parent folders are created only when the output is written.
    """
    from .errors import ConfigError

    if str(path) == "-":
        return
    p = Path(path)
    shown = repr(str(p))
    if directory:
        if p.exists() and not p.is_dir():
            raise ConfigError(option, f"{shown} exists and is not a directory")
        probe = p
    else:
        if p.is_dir():
            raise ConfigError(option, f"{shown} is a directory; expected a file name")
        for inp in inputs:
            try:
                same = p.exists() and Path(inp).exists() and os.path.samefile(p, inp)
            except OSError:
                same = False
            if same or p.resolve() == Path(inp).resolve():
                raise ConfigError(option, f"{shown} would overwrite the input {str(inp)!r}")
        probe = p.parent
    # the nearest existing ancestor must be a directory we can create files in
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise ConfigError(option, f"cannot write {shown}: {str(probe)!r} is not a directory")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".hyswarm-probe-", dir=probe)
    except OSError as exc:
        raise ConfigError(
            option, f"cannot write {shown}: {str(probe)!r} is not writable ({exc.strerror})"
        ) from None
    os.close(fd)
    os.unlink(tmp)
