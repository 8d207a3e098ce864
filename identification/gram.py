"""Cross-products of design columns over the row sets a cross-validation fits on.

A grid search solves the same linear least-squares problem for every grid point, on every training
set of the blocked cross-validation (`diagnose_stats.folds`) and on all rows. Only the searched
effect's columns change from one trial to the next, and the training sets are unions of a few
fixed pieces of the rows. So the rows are cut into *atoms* (rows that belong to exactly the same
registered row sets), and the Gram matrix X'Y of two column blocks is kept per atom: the normal
equations of any registered row set are then a sum over its atoms, and one pass over the rows
serves every training set. A block is the base columns, the target, or one effect's columns at
one value of its searched parameters.

Summing per-atom products changes only the order of the floating-point additions against forming
X[rows]'Y[rows] directly (a relative difference of order 1e-15 in each entry).
"""

from __future__ import annotations

from collections.abc import Hashable

import numpy as np

#: at most this many distinct row sets get atoms; a caller with more is served row by row
MAX_SETS = 32
#: keys of the blocks that take part in every product (the base columns and the target)
STEADY = frozenset({"base", "y"})
#: per-atom products kept before the cache starts over (each a few kB)
MAX_PAIRS = 20000


class AtomGrams:
    """Per-atom cross-products of column blocks for the row sets registered with `set_index`."""

    def __init__(self, n_rows: int):
        self.n_rows = n_rows
        self._sets: list[np.ndarray] = []           # registered boolean row sets, by identity
        self._bounds = np.array([0, n_rows])         # rows of atom a: order[bounds[a]:bounds[a + 1]]
        self._order = np.arange(n_rows)
        self._weights = np.ones((1, 1))              # [set, atom]: 1 where the atom lies in the set
        self._counts = np.array([n_rows])            # rows per registered set, then all rows
        self._steady_sums: dict[tuple, np.ndarray] = {}  # set sums of the products of STEADY blocks
        self._pairs: dict[tuple[Hashable, Hashable], np.ndarray] = {}
        self._sorted: dict[Hashable, np.ndarray] = {}  # blocks with their rows in atom order

    def set_index(self, rows: np.ndarray | None) -> int | None:
        """Index of the registered row set `rows` (registered now if new; -1: all rows), None when
        too many sets are registered already (or `rows` is no boolean mask of the rows)."""
        if rows is None:
            return -1
        self.register([rows])
        return next((i for i, r in enumerate(self._sets) if r is rows), None)

    def register(self, sets: list[np.ndarray]) -> None:
        """Register the new ones of `sets` (by identity; boolean masks of the rows, at most MAX_SETS
        in all) and cut the atoms once for all of them."""
        new: list[np.ndarray] = []
        for rows in sets:
            if len(self._sets) + len(new) >= MAX_SETS:
                break
            if rows.dtype == bool and rows.shape == (self.n_rows,) and not any(r is rows for r in self._sets + new):
                new.append(rows)
        if new:
            self._sets += new
            self._rebuild()

    def _rebuild(self) -> None:
        sig = np.stack(self._sets, axis=1) if self._sets else np.zeros((self.n_rows, 0), bool)
        # each row's membership pattern as one integer, the first set its most significant bit: its
        # numeric order is the rows' lexicographic order (the labels np.unique(sig, axis=0) gives)
        code = sig.astype(np.int64) @ (np.int64(1) << np.arange(sig.shape[1] - 1, -1, -1, dtype=np.int64))
        _, label = np.unique(code, return_inverse=True)
        label = label.reshape(-1)
        self._order = np.argsort(label, kind="stable")
        counts = np.bincount(label)
        self._bounds = np.concatenate([[0], np.cumsum(counts)])
        first = self._order[self._bounds[:-1]]               # one row of each atom
        member = sig[first].T if self._sets else np.ones((0, len(counts)), bool)
        # one row per registered set and a last one for all rows (index -1): a set's sum over its
        # atoms is then one matrix product
        self._weights = np.vstack([member, np.ones((1, len(counts)), bool)]).astype(float)
        self._counts = (self._weights @ counts).astype(int)
        self._pairs.clear()
        self._sorted.clear()
        self._steady_sums.clear()

    def count(self, index: int) -> int:
        """Rows in registered set `index` (-1: all rows)."""
        return int(self._counts[index])

    def gram(self, index: int, blocks: list[tuple[Hashable, np.ndarray]]) -> np.ndarray:
        """[X_1 .. X_m]'[X_1 .. X_m] over the rows of set `index` for the column blocks (key, X),
        X of shape (n_rows, p_i); a block's key names its columns (equal keys: equal columns)."""
        w = self._weights[index]
        sizes = [X.shape[1] for _, X in blocks]
        at = np.concatenate([[0], np.cumsum(sizes)])
        H = np.empty((at[-1], at[-1]))
        for i, (ki, Xi) in enumerate(blocks):
            for j in range(i, len(blocks)):
                kj, Xj = blocks[j]
                g = self._set_sum(index, w, ki, Xi, kj, Xj)
                H[at[i]:at[i + 1], at[j]:at[j + 1]] = g
                H[at[j]:at[j + 1], at[i]:at[i + 1]] = g.T
        return H

    def _set_sum(self, index: int, w: np.ndarray, ki, Xi, kj, Xj) -> np.ndarray:
        """Xi'Xj over the set with atom weights `w`; kept for two STEADY blocks (every trial needs it)."""
        key = (ki, kj, index)
        steady = ki in STEADY and kj in STEADY
        if steady and key in self._steady_sums:
            return self._steady_sums[key]
        P = self._pair(ki, Xi, kj, Xj)
        g = (w @ P.reshape(len(w), -1)).reshape(P.shape[1:])
        if steady:
            self._steady_sums[key] = g
        return g

    def _pair(self, ki: Hashable, Xi: np.ndarray, kj: Hashable, Xj: np.ndarray) -> np.ndarray:
        key = (ki, kj)
        out = self._pairs.get(key)
        if out is None:
            if len(self._pairs) > MAX_PAIRS:
                self._pairs.clear()
            Xo, Yo = self._in_order(ki, Xi), self._in_order(kj, Xj)
            b = self._bounds
            out = np.stack([Xo[b[a]:b[a + 1]].T @ Yo[b[a]:b[a + 1]] for a in range(len(b) - 1)])
            self._pairs[key] = out
        return out

    def _in_order(self, key: Hashable, X: np.ndarray) -> np.ndarray:
        """X with its rows in atom order; kept for the blocks every product uses (STEADY keys), not
        for a searched effect's columns, which each serve one grid point."""
        if key not in STEADY:
            return X[self._order]
        out = self._sorted.get(key)
        if out is None:
            out = self._sorted[key] = X[self._order]
        return out
