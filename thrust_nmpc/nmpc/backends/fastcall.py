"""CasADi Functions called through their buffers (:class:`FastCall`): numpy arrays bound once to a
Function's inputs and outputs, so that a call converts nothing (every compiled path's hot loop)."""

from __future__ import annotations

import numpy as np

__all__ = ["FastCall"]


class FastCall:
    """A CasADi Function evaluated through its buffer (``Function.buffer``): numpy arrays are bound
    once to its inputs and outputs (nonzeros, CasADi's column-major order), and a call converts
    nothing.  Converting numpy arrays to CasADi matrices and back costs tens of microseconds per
    argument, more than a warm-started SQP step's own arithmetic.

    ``arg[i]``, ``res[i]`` are the bound arrays (write inputs in place: ``fc.arg[0][:] = x``);
    :meth:`bind_arg` shares another array (e.g. an output of another FastCall) as input i.  Before
    each evaluation of a solver (``rebind``, the default) the outputs are zeroed and bound again:
    CasADi's HPIPM interface (3.8) adds parts of its solution into the output buffers instead of
    writing them, and leaves the buffer's output pointers unusable after a call (a second
    evaluation would write nothing).  A plain SX function writes every output nonzero and keeps
    its pointers: ``rebind=False`` skips that work (3-4 µs an output, measured)."""

    def __init__(self, f, rebind: bool = True):
        self.f, self.rebind = f, rebind
        self.buf, self._eval = f.buffer()
        self.arg = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self.res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self.arg):
            self.buf.set_arg(i, memoryview(a))
        self._views = [memoryview(r) for r in self.res]
        for i, v in enumerate(self._views):
            self.buf.set_res(i, v)

    def bind_arg(self, i: int, array: np.ndarray) -> None:
        if array.dtype != np.float64 or not array.flags.c_contiguous or array.size != self.f.nnz_in(i):
            raise ValueError(f"input {i} of {self.f.name()} needs {self.f.nnz_in(i)} contiguous float64 values")
        self.arg[i] = array
        self.buf.set_arg(i, memoryview(array))

    def __call__(self) -> int:
        """Evaluate; returns the function's return code (0: evaluated)."""
        buf = self.buf
        if self.rebind:
            for i, r in enumerate(self.res):
                r.fill(0.0)
                buf.set_res(i, self._views[i])
        self._eval()
        return buf.ret()

    def stats(self) -> dict:
        return self.buf.stats()


