"""Calling the generated CasADi functions from NumPy without copies.

:class:`BufferedCall` evaluates a function on preallocated arrays (CasADi's ``buffer()``
interface); :func:`mapped` is one function mapped over ``n`` columns, built once per size.
"""

from __future__ import annotations

import threading

import numpy as np

from sipctl.model import generated


class BufferedCall:
    """Zero-copy evaluation of a CasADi function on preallocated NumPy arrays."""

    def __init__(self, fn, n_out: int | None = None):
        self.fn = fn
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        n_out = fn.n_out() if n_out is None else n_out
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(n_out)]
        self.buf, self.trigger = fn.buffer()
        for i, a in enumerate(self.args):
            self.buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self.buf.set_res(i, memoryview(r))

    def __call__(self, *values) -> list[np.ndarray]:
        for a, v in zip(self.args, values, strict=True):
            a[...] = v
        self.trigger()
        return self.res


_PER_THREAD = threading.local()  # a BufferedCall's arrays are its own: one per thread


def mapped(name: str, n: int) -> BufferedCall:
    """Function ``name`` (:func:`sipctl.model.generated.function`) mapped over ``n`` columns,
    called zero-copy (column-major flat inputs); built once per ``(name, n)`` and thread (the
    buffers are the call's, so two threads never share one)."""
    calls = _PER_THREAD.__dict__.setdefault("calls", {})
    call = calls.get((name, n))
    if call is None:
        call = calls[name, n] = BufferedCall(generated.function(name).map(n))
    return call
