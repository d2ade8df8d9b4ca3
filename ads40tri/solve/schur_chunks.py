"""``H_fp H_pp^-1 H_pf`` chunk by chunk of points with similar fixes (numpy).

The points are sorted by the column blocks (fixes) they touch and cut into
chunks; a chunk's rows of ``H_pf`` laid out densely on the union of its
points' blocks make its share of the product one small dense matrix
product (:class:`ChunkPlan`). Used by :mod:`ads40tri.solve.normal_equations`.
"""

from __future__ import annotations

from functools import partial
from typing import TypeAlias

import numpy as np

from ads40tri.model.parallel import run_in_order

SCHUR_CHUNK = 12  # points per dense product when forming S (small products: BLAS stays single-threaded)
PIECE_VALUES = 1 << 17  # values of the chunks' products formed at once when forming S (1 MiB: they stay in cache)

Bucket: TypeAlias = tuple[int, int, int, np.ndarray, np.ndarray, np.ndarray]
"""A batch of chunks of equal union size ``u``: ``u``, its chunks, its first value in the layout, the chunks'
points (chunks, chunk), their columns in the matrix (chunks, 6u) and where their pairs start (chunks + 1,)."""


class ChunkPlan:
    """How to form ``H_fp H_pp^-1 H_pf`` from the (point, column block) pairs of ``H_pf``.

    The points are sorted by the column blocks (fixes) they touch and cut
    into chunks of ``chunk`` points. A chunk's rows of ``H_pf`` are laid out
    densely on the union of its points' blocks (``u`` blocks, ``x`` of shape
    (chunk, 3, 6u)), so its share of the product is one small dense matrix
    product ``x^T (H_pp^-1 x)``; chunks of equal ``u`` form one batch.
    Depends only on which pairs exist, not on their values.
    """

    def __init__(self, point: np.ndarray, col: np.ndarray, n_points: int, n_blocks: int, chunk: int | None = None) -> None:
        chunk = chunk or SCHUR_CHUNK
        n = point.size
        n_blocks = max(n_blocks, 1)
        self.chunk, self.size = chunk, 6 * n_blocks
        counts = np.bincount(point, minlength=n_points)
        first = np.cumsum(counts) - counts
        pattern = np.full((n_points, max(int(counts.max()) if n_points else 0, 1)), n_blocks)
        pattern[point, np.arange(n) - first[point]] = col
        rank = np.empty(n_points, dtype=np.int64)
        rank[np.lexsort(pattern.T[::-1])] = np.arange(n_points)  # similar patterns side by side
        n_chunks = -(-n_points // chunk)
        q, slot = np.divmod(rank[point], chunk)  # chunk and slot of each pair's point
        # the chunk's union of blocks, and each pair's position in it
        ukey, upos = np.unique(q * n_blocks + col, return_inverse=True)
        uchunk, ucol = np.divmod(ukey, n_blocks)
        width = np.bincount(uchunk, minlength=n_chunks)  # union size u of each chunk
        ustart = np.cumsum(width) - width
        upos = upos.ravel() - ustart[q]
        corder = np.argsort(width, kind="stable")  # batches: chunks of equal u
        sw = width[corder]
        bstart = np.flatnonzero(np.r_[True, sw[1:] != sw[:-1]]) if n_chunks else np.zeros(0, np.int64)
        bcount = np.diff(np.r_[bstart, n_chunks])
        bwidth = sw[bstart]
        local = np.empty(n_chunks, dtype=np.int64)
        local[corder] = np.arange(n_chunks) - np.repeat(bstart, bcount)
        batch = np.empty(n_chunks, dtype=np.int64)
        batch[corder] = np.repeat(np.arange(bstart.size), bcount)
        xsize = bcount * chunk * 18 * bwidth
        xoff = np.cumsum(xsize) - xsize
        # each pair's first element in its batch's x (chunks, chunk, 3, 6u): rows (slot, point coordinate),
        # columns (union position, 6); the pairs sorted by it, so that a batch's chunks hold consecutive pairs
        u6 = 6 * width[q]
        base = xoff[batch[q]] + (local[q] * chunk + slot) * 3 * u6 + 6 * upos
        self.pair_order = np.argsort(base, kind="stable")
        self.pair_base = base[self.pair_order]
        slot_points: np.ndarray = np.full(n_chunks * chunk, n_points)  # padding slots: an extra zero point
        slot_points[rank] = np.arange(n_points)
        slot_points = slot_points.reshape(n_chunks, chunk)
        # per batch of chunks: the chunks' columns in the (size, size) matrix and where their pairs start
        idt = np.int32 if self.size < 2**15 else np.intp
        self.buckets: list[Bucket] = []
        for b in np.flatnonzero(bwidth):
            u = int(bwidth[b])
            chunks = corder[bstart[b] : bstart[b] + bcount[b]]
            cols = (6 * ucol[ustart[chunks][:, None] + np.arange(u)])[:, :, None] + np.arange(6)
            starts = np.searchsorted(self.pair_base, xoff[b] + np.arange(chunks.size + 1) * chunk * 18 * u)
            self.buckets.append((u, chunks.size, int(xoff[b]), slot_points[chunks],
                                 cols.reshape(chunks.size, 6 * u).astype(idt), starts))

    def products(self, blocks: np.ndarray, hpp_inv: np.ndarray, piece: int | None = None) -> np.ndarray:
        """``H_fp H_pp^-1 H_pf`` (6 n_blocks, 6 n_blocks) from the pair blocks (n, 3, 6) of ``H_pf``.

        A batch's chunks are laid out and multiplied a piece at a time, at
        most ``piece`` values of products each (at least one chunk; default
        ``PIECE_VALUES``), so that no copy of all pairs is made. The pieces
        are formed on a few threads and added into the matrix in their
        order, on one thread at a time (:func:`~ads40tri.model.parallel.run_in_order`):
        each element sums its terms in the same order whatever the number
        of threads and the size of the pieces.
        """
        size = self.size
        hinv = np.concatenate([hpp_inv, np.zeros((1, 3, 3))])
        flat = blocks.reshape(-1, 18)
        out = np.zeros(size * size)
        pieces = [partial(self._piece, flat, hinv, bucket, c0, c1) for bucket, c0, c1 in self._pieces(piece)]
        run_in_order(pieces, lambda piece_values: np.add.at(out, *piece_values))
        return out.reshape(size, size)

    def _pieces(self, piece: int | None) -> list[tuple[Bucket, int, int]]:
        """The pieces of the products: ``(batch, first chunk, end chunk)``, in the order they are added."""
        piece = piece or PIECE_VALUES
        out = []
        for bucket in self.buckets:
            u, n = bucket[0], bucket[1]
            step = max(1, piece // (36 * u * u))
            out += [(bucket, c0, min(n, c0 + step)) for c0 in range(0, n, step)]
        return out

    def _piece(self, flat: np.ndarray, hinv: np.ndarray, bucket: Bucket, c0: int,
               c1: int) -> tuple[np.ndarray, np.ndarray]:
        """The chunks ``c0:c1`` of a batch: their products' flat positions in the matrix and their values.

        Parameters
        ----------
        flat : numpy.ndarray, shape (n, 18)
            The pair blocks of ``H_pf``, flattened.
        hinv : numpy.ndarray, shape (P + 1, 3, 3)
            ``H_pp^-1`` of every point and a zero block (padding slots).
        """
        c, size = self.chunk, self.size
        u, _n, xoff, slot_points, cols, starts = bucket
        within = (np.arange(3)[:, None] * 6 + np.arange(6)).ravel()  # (coordinate, column) of a block's elements
        lo, hi = starts[c0], starts[c1]
        x = np.zeros((c1 - c0) * c * 18 * u)
        first = self.pair_base[lo:hi] - (xoff + c0 * c * 18 * u)
        dest = first[:, None] + (within // 6) * (6 * u - 6) + within
        x[dest.ravel()] = flat[self.pair_order[lo:hi]].ravel()
        xb = x.reshape(c1 - c0, c, 3, 6 * u)
        yb = np.matmul(hinv[slot_points[c0:c1]], xb)  # the chunks' rows of W
        v = np.matmul(xb.reshape(-1, 3 * c, 6 * u).swapaxes(1, 2), yb.reshape(-1, 3 * c, 6 * u))
        pc = cols[c0:c1]
        return (pc[:, :, None] * pc.dtype.type(size) + pc[:, None, :]).ravel(), v.ravel()

__all__ = ["PIECE_VALUES", "SCHUR_CHUNK", "ChunkPlan"]
