"""NetVLAD aggregation layer (Arandjelovic et al., CVPR 2016).

For local features ``x_i`` (``D`` channels at every position ``i`` of the feature map):

* input normalisation: ``x_i <- x_i / ||x_i||`` (``normalize_input=True``);
* soft assignment: ``a_k(x_i) = softmax_k(w_k^T x_i + b_k)``, implemented by a 1x1 convolution
  with ``K`` output channels;
* residual aggregation: ``V_k = sum_i a_k(x_i) (x_i - c_k)`` with learnable centroids ``c_k``;
* intra-normalisation (L2 of every ``V_k``), then L2 normalisation of the flattened ``K*D``
  vector.

Initialisation ("vladv1", as in the NetVLAD paper's code): k-means centroids ``c_k`` of
L2-normalised training descriptors; ``alpha = -log(0.01) / mean(dot_1 - dot_2)`` where
``dot_1 >= dot_2`` are the two largest dot products between a descriptor and the normalised
centroids ``c_k / ||c_k||``; conv weight ``w_k = alpha * c_k / ||c_k||``; conv bias ``b_k = 0``.
(With unit-norm inputs and unit-norm assignment centres, ``-alpha/2 ||x - c||^2`` and
``alpha c^T x`` differ by a constant per descriptor, so vladv1 needs no bias; the bias stays a
trainable parameter initialised to 0.) vladv2 (distance-based alpha) is deliberately not
offered: the popular PyTorch port computes it from neighbour *indices* instead of distances.
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


class NetVLAD(nn.Module):
    """NetVLAD pooling: ``(B, D, H, W)`` local features -> ``(B, K*D)`` unit-norm descriptor.

    Parameters
    ----------
    num_clusters : int
        Number of clusters ``K``.
    dim : int
        Local feature dimension ``D`` (the backbone's ``out_channels``).
    alpha : float
        Initial soft-assignment sharpness (replaced by :meth:`init_from_centroids`).
    normalize_input : bool
        L2-normalise every local feature along channels before assignment and aggregation.
    """

    def __init__(self, num_clusters: int = 64, dim: int | None = None, alpha: float = 100.0,
                 normalize_input: bool = True) -> None:
        super().__init__()
        if dim is None or int(dim) <= 0:
            raise ValueError("NetVLAD: `dim` (local feature dimension) must be a positive int; "
                             "build the model with place_model.build_place_model to fill it from the backbone")
        if int(num_clusters) <= 0:
            raise ValueError(f"NetVLAD: num_clusters must be positive, got {num_clusters}")
        self.num_clusters, self.dim = int(num_clusters), int(dim)
        self.alpha = float(alpha)
        self.normalize_input = bool(normalize_input)
        self.conv = nn.Conv2d(self.dim, self.num_clusters, kernel_size=1, bias=True)
        self.centroids = nn.Parameter(torch.rand(self.num_clusters, self.dim))
        self._init_params()

    @property
    def output_dim(self) -> int:
        """Descriptor dimension ``K * D``."""
        return self.num_clusters * self.dim

    def _init_params(self) -> None:
        """Random-centroid default (vladv1 form with the random centroids)."""
        with torch.no_grad():
            c = F.normalize(self.centroids, dim=1)
            self.conv.weight.copy_((self.alpha * c)[:, :, None, None])
            self.conv.bias.zero_()

    @torch.no_grad()
    def init_from_centroids(self, centroids: np.ndarray | torch.Tensor,
                            descriptors: np.ndarray | torch.Tensor | None = None,
                            alpha: float | None = None) -> float:
        """vladv1 initialisation from k-means centroids.

        Parameters
        ----------
        centroids : (K, D) array
            k-means centroids of L2-normalised local descriptors.
        descriptors : (n, D) array, optional
            The (L2-normalised) descriptors used for k-means; they fix ``alpha``.
        alpha : float, optional
            Use this ``alpha`` instead of estimating it (e.g. from a cache).

        Returns
        -------
        float
            The ``alpha`` used.
        """
        c = np.asarray(centroids.detach().cpu() if torch.is_tensor(centroids) else centroids,
                       dtype=np.float32)
        if c.shape != (self.num_clusters, self.dim):
            raise ValueError(f"NetVLAD.init_from_centroids: centroids shape {c.shape} != "
                             f"({self.num_clusters}, {self.dim})")
        c_assign = c / np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-12)
        if alpha is None:
            if descriptors is None:
                raise ValueError("NetVLAD.init_from_centroids: give `descriptors` or `alpha`")
            alpha = vladv1_alpha(c_assign, descriptors)
        alpha = float(alpha)
        if not math.isfinite(alpha) or alpha <= 0:
            raise ValueError(f"NetVLAD.init_from_centroids: invalid alpha {alpha}")
        self.alpha = alpha
        dev, dt = self.centroids.device, self.centroids.dtype
        self.centroids.copy_(torch.from_numpy(c).to(dev, dt))
        self.conv.weight.copy_(torch.from_numpy(alpha * c_assign)[:, :, None, None].to(dev, dt))
        self.conv.bias.zero_()
        return alpha

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, d = x.shape[:2]
        if self.normalize_input:
            x = F.normalize(x, p=2, dim=1)
        assign = self.conv(x).flatten(2).softmax(dim=1)  # (B, K, N)
        x_flat = x.flatten(2)  # (B, D, N)
        # V_k = sum_i a_ik x_i - c_k sum_i a_ik   (memory O(B*K*D), identical to the residual form)
        vlad = torch.bmm(assign, x_flat.transpose(1, 2))  # (B, K, D)
        vlad = vlad - self.centroids.unsqueeze(0) * assign.sum(dim=2, keepdim=True)
        vlad = F.normalize(vlad, p=2, dim=2)  # intra-normalisation
        return F.normalize(vlad.reshape(b, -1), p=2, dim=1)

    def extra_repr(self) -> str:
        return f"num_clusters={self.num_clusters}, dim={self.dim}, normalize_input={self.normalize_input}"


def vladv1_alpha(centroids_normalised: np.ndarray, descriptors: np.ndarray | torch.Tensor) -> float:
    """``alpha = -log(0.01) / mean(dot_1 - dot_2)`` over descriptors (vladv1).

    ``dot_1 >= dot_2`` are the two largest dot products of a descriptor with the L2-normalised
    centroids, so that the assignment weight ratio of the nearest two centres is about 100.
    """
    x = np.asarray(descriptors.detach().cpu() if torch.is_tensor(descriptors) else descriptors,
                   dtype=np.float32)
    if x.ndim != 2 or x.shape[1] != centroids_normalised.shape[1] or len(x) == 0:
        raise ValueError(f"vladv1_alpha: descriptors shape {x.shape} incompatible with centroids "
                         f"{centroids_normalised.shape}")
    if centroids_normalised.shape[0] < 2:
        raise ValueError("vladv1_alpha: needs at least 2 centroids")
    dots = x @ centroids_normalised.T  # (n, K)
    top2 = -np.partition(-dots, 1, axis=1)[:, :2]
    top2.sort(axis=1)
    margin = float(np.mean(top2[:, 1] - top2[:, 0]))
    if margin <= 0:
        raise ValueError("vladv1_alpha: descriptors are equidistant to the two nearest centroids")
    return -math.log(0.01) / margin
