r"""Definiteness of stacks of small gain matrices, decided on the decimals the config wrote.

:func:`definite` is the one implementation behind the config's refusal of a Γ that is not
positive definite or a Δ that is not positive semidefinite and behind the ``gains.*``
checks.  Each distinct matrix is decided by exact rational :math:`LDL^T`
(:func:`hyswarm.rigorous.exact.ldl_psd`) of its decimals, so round-off cannot move a
verdict at any scale.  With ``screen_rtol`` (the config's loading path, where a stack may
hold one matrix per agent), a matrix whose floating-point smallest eigenvalue is beyond
``screen_rtol`` times its own 2-norm (the scale: a symmetric eigensolver's error is a few
units in the last place of it, and the decimals differ from the doubles by half an ulp per
entry) on either side is decided by that sign, and only the ones inside the band exactly.
"""

from __future__ import annotations

import numpy as np

from .exact import ldl_psd, matrix, transpose

__all__ = ["definite"]

SCREEN_RTOL = 1e-9
"""The default band of :func:`definite`'s screen, relative to each matrix's 2-norm."""


def _exact(m: np.ndarray, *, strict: bool, symmetrise: bool) -> bool:
    a = matrix(m, decimal=True)
    if symmetrise:
        at = transpose(a)
        a = [[x + y for x, y in zip(r, rt, strict=True)] for r, rt in zip(a, at, strict=True)]
    r = ldl_psd(a)
    return bool(r.psd and (not strict or r.rank == len(a)))


def definite(
    mats: np.ndarray, *, strict: bool, symmetrise: bool = False, screen_rtol: float | None = None
) -> bool:
    """Every matrix of the stack ``mats`` (..., k, k) is PSD (PD if ``strict``).

    ``symmetrise`` decides it for :math:`M + M^T` (formed exactly); otherwise every matrix
    must be exactly symmetric (``ValueError`` from :func:`ldl_psd`).  ``screen_rtol``: see
    the module docstring (``None``: every distinct matrix exactly).
    """
    arr = np.asarray(mats, dtype=float)
    k = arr.shape[-1]
    uniq = np.unique(arr.reshape(-1, k, k), axis=0)
    if screen_rtol is not None and uniq.shape[0]:
        sym = uniq + np.swapaxes(uniq, -1, -2) if symmetrise else uniq
        w = np.linalg.eigvalsh(sym)
        band = screen_rtol * np.max(np.abs(w), axis=-1)
        if np.any(w[:, 0] < -band):
            return False
        uniq = uniq[w[:, 0] <= band]  # clearly definite beyond the band: decided
    return all(_exact(m, strict=strict, symmetrise=symmetrise) for m in uniq)
