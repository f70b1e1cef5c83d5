"""Compiled kernels from the one Python source of the core (numba, cached on disk).

``@kernel`` marks a pure function of floats, tuples, NamedTuples of floats
and float64 arrays. With numba it is compiled once (``njit(cache=True)``,
so a later process loads machine code from ``__pycache__`` instead of
compiling again); without numba, or with ``TELEOP_JIT=0`` in the
environment, it stays the plain Python function. Both run the same source,
and the tests compare them bit for bit, so there is no second copy of any
equation that could drift.

numba's on-disk cache keys a function on its own file only: a kernel that
inlines one from another file would keep stale machine code after that file
changed. So the cache directory is named after a hash of every source file
of ``common`` (but the process runtime's, which holds no kernel) (``~/.cache/underwater-teleop/numba-<hash>``, or
``$TELEOP_NUMBA_CACHE``): any edit to the core starts a fresh cache.

Compiled code follows IEEE 754 like CPython: numba does not fuse or reorder
floating-point operations unless ``fastmath`` is asked for (it is not), and
``math.sin``/``exp`` call the same libm. ``python_mode()`` tells which.

LLVM's SLP vectorizer is switched on (numba leaves it off since 0.57, after
miscompiles reported in other code, mostly integer narrowing). It packs the
same operation on neighbouring scalars, the two axes of a ``Vec2`` say, into one
vector instruction: each lane is still the one IEEE operation, so the bits do
not change, and it cannot reorder a sum without ``fastmath``. Measured on the
offline loop: 5-7 % less time. The tests that compare the compiled kernels with
the same source run as Python, and the lanes with runs alone, are what would
catch a miscompile.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])


NO_KERNELS = ("runtime",)  # subpackages of ``common`` that define no kernel: not part of the key


def source_hash(root: Path | None = None) -> str:
    """A short hash of every ``*.py`` file under ``root`` (default: ``common``) but those of
    NO_KERNELS, paths and contents."""
    root = root or Path(__file__).parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        rel = p.relative_to(root)
        if rel.parts[0] in NO_KERNELS:
            continue
        h.update(rel.as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    base = os.environ.get("TELEOP_NUMBA_CACHE")
    if base is None:
        base = os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "underwater-teleop")
    return Path(base) / f"numba-{source_hash()}"


if os.environ.get("TELEOP_JIT", "1") != "0":
    # numba re-reads its config from the environment now and then: set both.
    os.environ["NUMBA_CACHE_DIR"] = str(cache_dir())
    os.environ["NUMBA_SLP_VECTORIZE"] = "1"
    # Never Intel's SVML where it is installed (read at numba's import): the vectorizers would
    # turn math.sin/exp calls into its vector calls, whose bits are not libm's.
    os.environ["NUMBA_DISABLE_INTEL_SVML"] = "1"
try:
    import numba
    from numba.core import config as numba_config
except ImportError:  # pragma: no cover - numba is a dependency; this keeps the core importable without it
    numba = None

ENABLED = numba is not None and os.environ.get("TELEOP_JIT", "1") != "0"
if ENABLED:
    numba_config.CACHE_DIR = str(cache_dir())
    numba_config.SLP_VECTORIZE = 1


def kernel(
    fn: F | None = None, *, divide_unchecked: bool = False, inline: bool = False, machine_inline: bool = False
) -> Any:
    """Compile ``fn`` with numba (nopython, cached, GIL released, no reference counting)
    when enabled. A kernel never allocates: every array it touches is owned by its
    caller, so numba's atomic reference counts on them (``NRT_incref``/``decref`` on
    every view and every array pulled out of a NamedTuple, ~15 % of the offline loop)
    are left out.

    ``@kernel(divide_unchecked=True)``: float division without Python's zero check
    (numba's ``error_model="numpy"``), whose raise branch stops LLVM from vectorizing
    a loop that inlines the function. Only for functions whose divisors cannot be
    zero; as plain Python they would still raise.

    ``@kernel(inline=True)``: inlined into every compiled caller (numba's
    ``inline="always"``): LLVM does not inline across numba's functions by itself, and
    a loop over SIMD lanes vectorizes only if its whole body is in view. numba inlines
    its own IR, so it types and lowers the function again at every call site.

    ``@kernel(machine_inline=True)``: compiled once as a function of its own, whose LLVM
    code is then inlined into each compiled caller (numba's ``forceinline``, LLVM's
    ``alwaysinline``): the run time of an inlined call at the compile cost of a call. For
    a large function called from a few places (``side_control``: measured, the offline
    loop as fast as with ``inline=True``, compiled in half the time and a third of the
    memory)."""
    if fn is None:
        return lambda f: kernel(f, divide_unchecked=divide_unchecked, inline=inline, machine_inline=machine_inline)
    if not ENABLED:
        return fn
    model = "numpy" if divide_unchecked else "python"
    how = "always" if inline else "never"
    return numba.njit(cache=True, nogil=True, _nrt=False, error_model=model, inline=how,
                      forceinline=machine_inline)(fn)  # fmt: skip


def entry(fn: F) -> F:
    """``kernel`` with numba's runtime on: for the few functions that take the typed
    lists of ``handle`` (the processes' entry points) and call kernels."""
    if not ENABLED:
        return fn
    return numba.njit(cache=True, nogil=True)(fn)  # type: ignore[no-any-return]


def handle(x: Any) -> list[Any]:
    """``[x]``, as a numba typed list when compiled: it crosses into compiled code as
    one pointer, where a nested NamedTuple is re-typed field by field on every call
    (~25 us for a side's parameters). Built by a cached kernel, so a process does not
    compile the list's methods at start-up (~1 s)."""
    if not ENABLED:
        return [x]
    return _box(x)  # type: ignore[no-any-return]


if ENABLED:
    from numba.typed import List

    @numba.njit(cache=True)
    def _box(x: Any) -> Any:
        out = List()
        out.append(x)
        return out


def python_mode() -> bool:
    """True when kernels run as plain Python (no numba, or TELEOP_JIT=0)."""
    return not ENABLED
