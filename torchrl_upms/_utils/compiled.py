"""CompiledOrEager: ``torch.compile`` a hot function, and fall back to eager if it fails.

Compilation fails on some machines (no C++ compiler for the CPU backend, an unsupported op in
a new torch): the first call then warns once, naming the function and the error, and every
call from then on runs the eager function. A compiled function's results equal the eager ones
up to float rounding (fused kernels sum in another order), so a seeded run with compilation
on does not repeat the counts of the same seed with it off.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any


class CompiledOrEager:
    """Calls ``torch.compile(fn)``; on its first failure warns and calls ``fn`` from then on.

    Args:
        fn: the eager function.
        name: how the warning names it.
        **options: ``torch.compile`` options (default ``dynamic=False``: one graph per shape).

    Examples:
        >>> import torch
        >>> double = CompiledOrEager(lambda x: x * 2, "double")
        >>> double(torch.ones(2)).tolist()
        [2.0, 2.0]
    """

    def __init__(self, fn: Callable, name: str, **options: Any) -> None:
        import torch

        self.eager, self.name = fn, name
        self.compiled: Callable | None = torch.compile(fn, **{"dynamic": False, **options})

    @property
    def is_compiled(self) -> bool:
        """False once compilation has failed (every call is eager)."""
        return self.compiled is not None

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if self.compiled is not None:
            try:
                return self.compiled(*args, **kwargs)
            except Exception as err:  # any compiler failure: the eager function still works
                warnings.warn(
                    f"torch.compile of {self.name} failed ({type(err).__name__}: {err}); "
                    "running it eagerly from now on.",
                    RuntimeWarning,
                    stacklevel=2,
                )
                self.compiled = None
        return self.eager(*args, **kwargs)
