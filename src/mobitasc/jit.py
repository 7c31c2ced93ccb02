"""Compiled kernels and the switch that runs their numpy definitions instead.

Each piece of the cycle's mathematics is written twice, side by side in the module that owns it:
a plain numpy definition, written like the paper, and a numba kernel of the same signature that
does the same in one compiled call (a control cycle is a few hundred flops on small matrices;
as numpy calls its interpreter overhead dominated). The kernel is what runs; with the
environment variable ``MOBITASC_NO_JIT=1`` the numpy definitions run instead, and nothing is
compiled. The tests compare the two on the same inputs.

    def damped_inverse(A, ...):          # the definition
        ...
    _damped_inverse_kernel = compiled(_scalar_loops)
    damped_inverse_step = choose(_damped_inverse_kernel, damped_inverse)
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator

from numba import njit
from numba.core import event

JIT_ENABLED = os.environ.get("MOBITASC_NO_JIT", "").strip().lower() not in ("1", "true", "yes", "on")


def compiled(function: Callable) -> Callable:
    """``function`` compiled by numba on its first call, the machine code cached between processes."""
    return njit(cache=True)(function)


def choose(kernel: Callable, definition: Callable) -> Callable:
    """The kernel, or with MOBITASC_NO_JIT=1 the numpy definition it must agree with."""
    return kernel if JIT_ENABLED else definition


class _FirstCompile(event.Listener):
    """Calls ``notify`` once, when numba starts compiling: a kernel had no machine code in the cache."""

    def __init__(self, notify: Callable[[], None]):
        self._tell, self.told = notify, False

    def on_start(self, _event) -> None:
        if not self.told:
            self.told = True
            self._tell()

    def on_end(self, _event) -> None:
        pass


@contextlib.contextmanager
def compile_notice(notify: Callable[[], None]) -> Iterator[None]:
    """Within the block, call ``notify()`` before the first kernel compiles (a cache hit compiles
    nothing, so a warm install is never told)."""
    with event.install_listener("numba:compile", _FirstCompile(notify)):
        yield
