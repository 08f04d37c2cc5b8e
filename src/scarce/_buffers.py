"""A growable array: amortised O(1) appends of row blocks (the trial store's buffers)."""

from __future__ import annotations

import numpy as np

__all__ = ["Rows"]


class Rows:
    """A growable 2-D (or 1-D) array: amortised O(1) appends of row blocks."""

    def __init__(self, width: int | None, dtype: type, fill: float) -> None:
        self.width = width
        self.dtype = dtype
        self.fill = fill
        shape = (8,) if width is None else (8, width)
        self.buf: np.ndarray = np.full(shape, fill, dtype=dtype)
        self.n = 0

    def view(self) -> np.ndarray:
        return self.buf[: self.n]

    def widen(self, width: int) -> None:
        assert self.width is not None
        if width <= self.width:
            return
        new: np.ndarray = np.full((self.buf.shape[0], width), self.fill, dtype=self.dtype)
        new[:, : self.width] = self.buf
        self.buf, self.width = new, width

    def append(self, rows: np.ndarray) -> None:
        k = rows.shape[0]
        if self.n + k > self.buf.shape[0]:
            cap = max(2 * self.buf.shape[0], self.n + k)
            shape = (cap,) if self.width is None else (cap, self.width)
            new: np.ndarray = np.full(shape, self.fill, dtype=self.dtype)
            new[: self.n] = self.buf[: self.n]
            self.buf = new
        if self.width is None:
            self.buf[self.n : self.n + k] = rows
        else:
            self.buf[self.n : self.n + k, : rows.shape[1]] = rows
        self.n += k
