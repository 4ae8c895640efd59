"""Graph attention autoencoder (paper Eq. gaae_enc / gaae_dec / gaae_loss) in plain torch.

Encoder: one graph-attention layer as in the paper (GAT-style additive attention,
softmax over each node's neighbourhood in G_R plus itself, ELU), or two (hidden
layer, ELU, then z).  Decoder: sigma(z_i' z_j).  Loss: the weighted reconstruction
||W . (G_R - sigma(Z Z'))||_F^2 evaluated on the edges of G_R (weight W_ij) and on
as many sampled non-edges (target 0, weight w_zero, rescaled to stand for all of
them): the full M x M reconstruction is never formed.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import torch
from torch import nn

__all__ = ["GATLayer", "GAAE", "train_gaae", "encode_new", "cap_degree"]


def cap_degree(G: sp.spmatrix, d: int, symmetric: bool = True) -> sp.csr_matrix:
    """Keep each row's ``d`` largest entries (0: all), then max(G, G') if ``symmetric``."""
    G = sp.csr_matrix(G)
    if d <= 0 or G.nnz == 0 or int(np.diff(G.indptr).max()) <= d:
        return G
    rows, cols, vals = [], [], []
    for i in range(G.shape[0]):
        a, b = G.indptr[i], G.indptr[i + 1]
        v = G.data[a:b]
        keep = np.argpartition(-v, d - 1)[:d] if b - a > d else np.arange(b - a)
        rows.append(np.full(keep.size, i))
        cols.append(G.indices[a:b][keep])
        vals.append(v[keep])
    H = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=G.shape)
    return H.maximum(H.T).tocsr() if symmetric else H


class GATLayer(nn.Module):
    def __init__(self, d_in: int, d_out: int) -> None:
        super().__init__()
        self.W = nn.Linear(d_in, d_out, bias=False)
        self.a_src = nn.Parameter(torch.empty(d_out))
        self.a_dst = nn.Parameter(torch.empty(d_out))
        nn.init.normal_(self.a_src, std=0.1)
        nn.init.normal_(self.a_dst, std=0.1)

    def forward(self, h_dst: torch.Tensor, h_src: torch.Tensor, dst: torch.Tensor, src: torch.Tensor
                ) -> torch.Tensor:
        """Messages src -> dst; every dst must have at least one incoming edge (self loop)."""
        wd, ws = self.W(h_dst), self.W(h_src)
        e = nn.functional.leaky_relu((wd * self.a_dst).sum(-1)[dst] + (ws * self.a_src).sum(-1)[src], 0.2)
        w = torch.exp(e.clamp(-30.0, 30.0))   # bounded logits: no per-node max needed for a stable softmax
        den = torch.zeros(wd.shape[0], dtype=w.dtype).index_add_(0, dst, w)
        alpha = w / den[dst].clamp_min(1e-12)
        out = torch.zeros_like(wd).index_add_(0, dst, alpha[:, None] * ws[src])
        return out


class GAAE(nn.Module):
    """One attention layer (the paper's encoder, z = ELU(sum alpha W x)) or two (hidden, then z)."""

    def __init__(self, d_in: int, hidden: int, d_out: int, layers: int = 1) -> None:
        super().__init__()
        self.layers = int(layers)
        self.l1 = GATLayer(d_in, hidden if self.layers == 2 else d_out)
        self.l2 = GATLayer(hidden, d_out) if self.layers == 2 else None

    def encode(self, x: torch.Tensor, dst: torch.Tensor, src: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = nn.functional.elu(self.l1(x, x, dst, src))
        if self.l2 is None:
            return h, h
        return h, self.l2(h, h, dst, src)


def _edges_with_self(G: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray]:
    coo = sp.coo_matrix(G)
    n = G.shape[0]
    dst = np.concatenate([coo.row, np.arange(n)])
    src = np.concatenate([coo.col, np.arange(n)])
    return dst, src


def train_gaae(X: np.ndarray, G: sp.csr_matrix, Wconf: sp.csr_matrix, hidden: int = 32, d_out: int = 16,
               epochs: int = 150, lr: float = 0.01, neg_ratio: float = 1.0, w_zero: float = 0.05,
               seed: int = 0, layers: int = 1, tol: float = 0.0, history: list | None = None
               ) -> tuple[GAAE, np.ndarray, np.ndarray]:
    """Train on (X, G_R) full-batch with Adam; returns (model, H1, Z) as numpy.

    Early stopping: with ``tol`` > 0, stop once the loss fell by less than ``tol`` (relative)
    over the last 10 epochs (the sampled non-edges make single-epoch losses noisy; 10-epoch
    windows are not).  ``history`` (a list) receives the loss of every epoch run."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)     # the graphs are small per op; more threads only contend (measured)
    try:
        return _train(X, G, Wconf, hidden, d_out, epochs, lr, neg_ratio, w_zero, seed, layers, tol, history)
    finally:
        torch.set_num_threads(threads)


def _train(X: np.ndarray, G: sp.csr_matrix, Wconf: sp.csr_matrix | None, hidden: int, d_out: int, epochs: int,
           lr: float, neg_ratio: float, w_zero: float, seed: int, layers: int, tol: float = 0.0,
           history: list | None = None) -> tuple[GAAE, np.ndarray, np.ndarray]:
    g = torch.Generator().manual_seed(int(seed))
    torch.manual_seed(int(seed))
    n = X.shape[0]
    model = GAAE(X.shape[1], hidden, d_out, layers)
    x = torch.as_tensor(np.asarray(X, np.float32))
    dst, src = (torch.as_tensor(a) for a in _edges_with_self(G))
    coo = sp.coo_matrix(G)
    wfull = np.asarray(sp.csr_matrix(Wconf)[coo.row, coo.col]).ravel().astype(np.float32) if Wconf is not None \
        else np.ones(coo.nnz, np.float32)
    n_edges = max(coo.nnz, 1)
    # G_R and W are symmetric and sigma(z_i'z_j) is too: the loss over (i, j) and (j, i) is
    # twice the loss over i < j, so only the upper triangle is reconstructed (weight 2), and the
    # sampled non-edges are half as many (their mean is what estimates the zero entries' sum)
    up = coo.row < coo.col
    er, ec = torch.as_tensor(coo.row[up]), torch.as_tensor(coo.col[up])
    ev = torch.as_tensor(coo.data[up].astype(np.float32))
    wv2 = torch.as_tensor(2.0 * wfull[up] ** 2)
    n_neg = max(1, int(neg_ratio * n_edges) // 2)
    n_zero_total = max(n * n - n - coo.nnz, 1)
    neg_scale = float(n_zero_total) / n_neg      # the sampled pairs' mean stands for every zero entry
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    hist: list[float] = [] if history is None else history
    for ep in range(int(epochs)):
        opt.zero_grad()
        _, z = model.encode(x, dst, src)
        rec = torch.sigmoid((z[er] * z[ec]).sum(-1))
        loss = (wv2 * (ev - rec) ** 2).sum()
        ni = torch.randint(0, n, (n_neg,), generator=g)
        nj = torch.randint(0, n, (n_neg,), generator=g)
        rneg = torch.sigmoid((z[ni] * z[nj]).sum(-1))
        loss = loss + w_zero * w_zero * neg_scale * (rneg ** 2).sum()
        loss = loss / n_edges
        loss.backward()
        opt.step()
        hist.append(float(loss.detach()))
        if tol > 0 and ep >= 20 and hist[-11] - hist[-1] < tol * abs(hist[-11]):
            break
    with torch.no_grad():
        h, z = model.encode(x, dst, src)
    return model, h.numpy().astype(float), z.numpy().astype(float)


@torch.no_grad()
def encode_new(model: GAAE, Xq: np.ndarray, Xref: np.ndarray, Href: np.ndarray, G_q: sp.csr_matrix
               ) -> np.ndarray:
    """Embeddings of new events whose neighbours (rows of G_q) are reference (training) events."""
    nq = Xq.shape[0]
    coo = sp.coo_matrix(G_q)
    # nodes: 0..nq-1 queries, nq.. reference; messages ref -> query and query -> itself
    dst = torch.as_tensor(np.concatenate([coo.row, np.arange(nq)]))
    src_ref = np.concatenate([coo.col + nq, np.arange(nq)])
    src = torch.as_tensor(src_ref)
    x_all = torch.as_tensor(np.vstack([Xq, Xref]).astype(np.float32))
    h_q = nn.functional.elu(model.l1(x_all[:nq], x_all, dst, src))
    if model.l2 is None:
        return h_q.numpy().astype(float)
    h_all = torch.cat([h_q, torch.as_tensor(Href.astype(np.float32))])
    z_q = model.l2(h_all[:nq], h_all, dst, src)
    return z_q.numpy().astype(float)
