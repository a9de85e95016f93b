"""Conic programmes assembled straight into Clarabel's form: A x + s = b, s in a product of cones.

The convex programmes solved once per iteration (the auxiliaries' paths, UAV 1's SCA step above
the DPP sizes) are built here from numpy index arrays rather than through cvxpy, whose
canonicalisation of a programme that changes every step cost more than Clarabel's solve."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp

#: One term of an affine expression: (variable indices, one per cone; coefficient(s)).
Term = tuple[np.ndarray, float | np.ndarray]
#: Clarabel's statuses whose answer is used: solved, or almost (cvxpy's optimal_inaccurate).
CLARABEL_USABLE = ("Solved", "AlmostSolved")


class Variables:
    """The variable vector's layout, block by block in the order taken."""

    def __init__(self, first: int = 0) -> None:
        self.n = first

    def block(self, size: int) -> np.ndarray:
        """The indices of the next `size` variables."""
        idx = np.arange(self.n, self.n + size)
        self.n += size
        return idx


class ConicRows:
    """A growing conic constraint system A x + s = b, s in the cones, in the order added."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []
        self.b: list[np.ndarray] = []
        self.cones: list[object] = []
        self.n = 0

    def add(self, r: np.ndarray, c: np.ndarray, v: np.ndarray, b: np.ndarray) -> int:
        """Entries at local rows r (0-based within this block) of A; returns the next free row."""
        self.rows.append(np.asarray(r) + self.n)
        self.cols.append(np.asarray(c))
        self.vals.append(np.asarray(v, float))
        self.b.append(np.asarray(b, float))
        self.n += len(b)
        return self.n

    def triples(self, count: int, parts: Sequence[Sequence[Term]], const: np.ndarray, cone: object) -> None:
        """`count` 3-dimensional cones, one per i: component k is const[i, k] + sum of coef *
        x[idx[i]] over parts[k]'s terms (a coefficient is a scalar or one per cone)."""
        base = 3 * np.arange(count)
        r, c, v = [], [], []
        for k, terms in enumerate(parts):
            for idx, coef in terms:
                r.append(base + k)
                c.append(np.asarray(idx))
                v.append(-np.broadcast_to(np.asarray(coef, float), (count,)))
        self.add(np.concatenate(r) if r else np.zeros(0, int), np.concatenate(c) if c else np.zeros(0, int),
                 np.concatenate(v) if v else np.zeros(0), np.asarray(const, float).reshape(count, 3).ravel())
        self.cones += [cone] * count

    def soc(self, count: int, t_terms: list[tuple[np.ndarray, float]], x_terms: list[tuple[np.ndarray, np.ndarray, float]],
            t_const: float | np.ndarray, x_const: np.ndarray) -> None:
        """`count` 3-dimensional second-order cones, one per i: (t_const[i] + sum c t_var[i],
        x_const[i] + sum c x_var[i, :]). t_terms: (variable index (count,), coefficient);
        x_terms: (index of the x column (count,), of the y column (count,), coefficient)."""
        import clarabel

        const = np.empty((count, 3))
        const[:, 0] = t_const
        const[:, 1:] = x_const
        parts = [list(t_terms), [(ix, coef) for ix, _, coef in x_terms], [(iy, coef) for _, iy, coef in x_terms]]
        self.triples(count, parts, const, clarabel.SecondOrderConeT(3))

    def matrix(self, n_var: int) -> tuple[sp.csc_matrix, np.ndarray]:
        """A (rows x n_var, CSC) and b."""
        a = sp.csc_matrix((np.concatenate(self.vals), (np.concatenate(self.rows), np.concatenate(self.cols))), shape=(self.n, n_var))
        return a, np.concatenate(self.b)


__all__ = ["CLARABEL_USABLE", "ConicRows", "Term", "Variables"]
