"""Laplacian spectra of the graphs that occur: lambda_2,m, lambda_m and lambda_bar_m
(Lemma 3.2, property 8), and the gains K of law 5.1."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .graphs import GraphSequence

_EIG_TOL = 1e-9  # eigenvalues below this (relative to n) count as zero


def algebraic_connectivity(L: np.ndarray) -> float:
    """lambda_2: the second smallest eigenvalue of a Laplacian (> 0 iff connected)."""
    if L.shape[0] < 2:
        raise ValueError("lambda_2 needs at least two nodes")
    return float(np.linalg.eigvalsh(L)[1])


def smallest_nonzero_eigenvalue(L: np.ndarray) -> float | None:
    """Smallest nonzero eigenvalue of a Laplacian (None for the graph without edges).

    This is what Lemma 3.2's lambda_bar_m means: read literally, the infimum of
    v^T L v / v^T v over {v : L v != 0} is 0 (add a small component outside ker L to a
    kernel vector); the proof uses it as the smallest nonzero eigenvalue.
    """
    ev = np.linalg.eigvalsh(L)
    nonzero = ev[ev > _EIG_TOL * max(1, L.shape[0])]
    return float(nonzero[0]) if nonzero.size else None


def gain_vector(K: Any, n: int, k: float) -> np.ndarray:
    """Diagonal of K > 0: None -> k I; a number -> that times I; a vector; a diagonal matrix."""
    if K is None:
        K = k
    arr = np.asarray(K, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif arr.ndim == 2:
        if arr.shape != (n, n) or np.any(arr - np.diag(np.diag(arr))):
            raise ValueError(f"K must be a diagonal {n}x{n} matrix")
        arr = np.diag(arr).copy()
    if arr.shape != (n,) or not np.all(arr > 0) or not np.all(np.isfinite(arr)):
        raise ValueError(f"K must have {n} positive finite diagonal entries, got {arr!r}")
    return arr


def lambda_m_factor(K_diag: Sequence[float] | np.ndarray) -> float:
    """(beta^T 1)^2 / (n beta^T beta), beta = K^-1 1: lambda_m = factor * lambda_2,m.

    Equals 1 for K = k I and is < 1 otherwise (Cauchy-Schwarz).
    """
    beta = 1.0 / np.asarray(K_diag, dtype=float)
    return float(beta.sum() ** 2 / (beta.size * beta @ beta))


def lambda_m_exact(L: np.ndarray, K_diag: Sequence[float] | np.ndarray) -> float:
    """min v^T L v / v^T v over v != 0 with beta^T v = 0 (the value property 8 bounds below)."""
    beta = 1.0 / np.asarray(K_diag, dtype=float)
    n = beta.size
    # Orthonormal basis of beta-perp: the last n-1 columns of a QR of [beta, I].
    q, _ = np.linalg.qr(np.column_stack([beta, np.eye(n)]))
    B = q[:, 1:n]
    return float(np.linalg.eigvalsh(B.T @ L @ B)[0])


@dataclass(frozen=True)
class Spectral:
    """lambda_2,m: min lambda_2 over the connected graphs that occur (None if none does);
    lambda_m = lambda_m_factor * lambda_2,m (property 8, for the given K); lambda_bar_m:
    smallest nonzero Laplacian eigenvalue over every graph that occurs (None: no edges ever).
    """

    lambda_2m: float | None
    lambda_m: float | None
    lambda_m_factor: float
    lambda_bar_m: float | None


GraphSpectrum = tuple[float | None, float | None]  # (lambda_2, smallest nonzero eigenvalue)


def graph_spectra(seq: GraphSequence) -> list[GraphSpectrum]:
    """Per distinct graph: (lambda_2, smallest nonzero eigenvalue), one eigvalsh each."""
    if seq.n < 2:
        return [(None, None)] * len(seq.graphs)
    # One dense eigvalsh per distinct graph: O(n^3) each.  (Measured here: a batched call
    # on a stack of Laplacians was no faster single-threaded and several times slower with
    # a multi-threaded BLAS on a loaded machine.)
    out: list[GraphSpectrum] = []
    tol = _EIG_TOL * seq.n
    for g in range(len(seq.graphs)):
        ev = np.linalg.eigvalsh(seq.laplacian(g))
        nonzero = ev[ev > tol]
        out.append((float(ev[1]), float(nonzero[0]) if nonzero.size else None))
    return out


def spectral_constants(seq: GraphSequence, K_diag: Sequence[float] | np.ndarray,
                       spectra: Sequence[GraphSpectrum] | None = None) -> Spectral:
    """Lemma 3.2 property 8 over the graphs of ``seq`` (``spectra``: from :func:`graph_spectra`)."""
    factor = lambda_m_factor(K_diag)
    if seq.n < 2:
        return Spectral(None, None, factor, None)
    spectra = graph_spectra(seq) if spectra is None else spectra
    l2 = [sp[0] for sp, c in zip(spectra, seq.graph_connected) if c]
    nz = [sp[1] for sp in spectra if sp[1] is not None]
    l2m = min(l2) if l2 else None
    return Spectral(l2m, None if l2m is None else factor * l2m, factor, min(nz) if nz else None)
