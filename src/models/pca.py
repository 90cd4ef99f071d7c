"""PCA-whitening layer for NetVLAD descriptors (applied at evaluation).

``y = normalize(W (x - mu))`` with ``W = diag(1/sqrt(lambda + eps)) U^T`` built from the top
``out_dim`` principal directions ``U`` and variances ``lambda`` of the database descriptors.
Components the database does not span (rank below ``out_dim``, e.g. duplicate descriptors) get
zero weight.
"""
from __future__ import annotations

import warnings

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


# Variances at or below this fraction of the largest are float32 rounding noise of the products in
# ``fit`` (measured at ~1e-7 for duplicated descriptors, independent of n and in_dim): such
# components are treated as absent.
_RANK_RTOL = 100 * float(np.finfo(np.float32).eps)


class PCAWhitening(nn.Module):
    """Project, whiten and L2-normalise descriptors.

    Parameters
    ----------
    in_dim : int
        Input descriptor dimension (e.g. ``K*D`` of NetVLAD).
    out_dim : int
        Number of principal components kept (4096 in the NetVLAD paper).
    eps : float
        Added to the variances before the inverse square root (relative to the largest one).
    """

    def __init__(self, in_dim: int, out_dim: int = 4096, eps: float = 1e-6) -> None:
        super().__init__()
        if not 0 < int(out_dim) <= int(in_dim):
            raise ValueError(f"PCAWhitening: out_dim={out_dim} must lie in (0, in_dim={in_dim}]")
        self.in_dim, self.out_dim, self.eps = int(in_dim), int(out_dim), float(eps)
        self.register_buffer("mean", torch.zeros(self.in_dim))
        self.register_buffer("proj", torch.zeros(self.out_dim, self.in_dim))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    @property
    def is_fitted(self) -> bool:
        return bool(self.fitted.item())

    @torch.no_grad()
    def fit(self, descriptors: np.ndarray | torch.Tensor) -> "PCAWhitening":
        """Fit on ``(n, in_dim)`` database descriptors; needs ``n > out_dim``.

        Uses the ``n x n`` Gram matrix when ``n < in_dim`` (memory ``O(n^2)`` instead of
        ``O(in_dim^2)``), the covariance otherwise; products in float32, eigen-decomposition in
        float64. When the descriptors span fewer than ``out_dim`` components (variance at most
        ``100 * float32 eps`` of the largest), the missing ones get zero weight and a
        ``RuntimeWarning`` says how many carry information.
        """
        x = descriptors.detach().cpu().numpy() if torch.is_tensor(descriptors) else np.asarray(descriptors)
        if x.ndim != 2 or x.shape[1] != self.in_dim:
            raise ValueError(f"PCAWhitening.fit: descriptors shape {x.shape}, expected (n, {self.in_dim})")
        n = x.shape[0]
        if n <= self.out_dim:
            raise ValueError(f"PCAWhitening.fit: {n} descriptors cannot give {self.out_dim} components; "
                             f"need more than out_dim descriptors (lower pca_dim)")
        # big products in float32 (the data's own size), eigen-decomposition in float64
        mu = x.astype(np.float64).mean(axis=0)
        xc = (x - mu).astype(np.float32)
        if n < self.in_dim:
            gram = (xc @ xc.T).astype(np.float64)
            lam, v = np.linalg.eigh(gram)
            order = np.argsort(lam)[::-1][: self.out_dim]
            lam, v = np.maximum(lam[order], 0.0), v[:, order]
        else:
            cov = (xc.T @ xc).astype(np.float64)
            lam, u = np.linalg.eigh(cov)
            order = np.argsort(lam)[::-1][: self.out_dim]
            lam, u = np.maximum(lam[order], 0.0), u[:, order]
        # components with (numerically) zero variance are not spanned by the data: zero weight (in
        # the Gram route their directions would be rounding noise divided by ~0); lam is sorted in
        # decreasing order, so the kept components are the first `rank`
        rank = int((lam > lam[0] * _RANK_RTOL).sum())
        if rank < self.out_dim:
            warnings.warn(f"PCAWhitening.fit: the {n} descriptors span only {rank} of out_dim={self.out_dim} "
                          f"components (duplicate or degenerate descriptors); the other {self.out_dim - rank} "
                          f"get zero weight (lower pca_dim)", RuntimeWarning, stacklevel=3)  # past torch.no_grad
        if n < self.in_dim:
            u = (xc.T @ v[:, :rank].astype(np.float32)).astype(np.float64)
            u /= np.sqrt(lam[:rank])[None, :]  # (in_dim, rank) unit columns
            if rank < self.out_dim:
                u = np.concatenate([u, np.zeros((self.in_dim, self.out_dim - rank))], axis=1)
        else:
            u[:, rank:] = 0.0
        var = lam / max(n - 1, 1)
        w = u / np.sqrt(var + self.eps * max(var[0], 1e-30))[None, :]
        self.mean.copy_(torch.from_numpy(mu).to(self.mean.dtype))
        self.proj.copy_(torch.from_numpy(w.T).to(self.proj.dtype))
        self.fitted.fill_(True)
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (torch.jit.is_tracing() or torch.onnx.is_in_onnx_export()) and not self.is_fitted:
            raise RuntimeError("PCAWhitening: call .fit(database_descriptors) before using the layer")
        y = (x - self.mean) @ self.proj.T
        return F.normalize(y, p=2, dim=-1)

    def extra_repr(self) -> str:
        return f"in_dim={self.in_dim}, out_dim={self.out_dim}"
