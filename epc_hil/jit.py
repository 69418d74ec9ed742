"""numba compilation whose on-disk cache knows what the compiled code depends on."""

import hashlib
from pathlib import Path
from types import ModuleType

import numba

jit = numba.njit(cache=True)

# For compiled code that allocates nothing and only works in the arrays its caller passes
# in, which live until the call returns (the plant's step): without numba's reference
# counting (NRT). With it, each array argument of each inner call costs an atomic increment
# and decrement (some 200 a period in the plant's step) and each array passed in from Python
# a heap block for its count: together 40 % of the time of the plant's two calls a period.
# A function that allocates an array fails to compile with it ("NRT required but not enabled").
# ``_nrt`` is an option numba does not document: a release without it compiles the kernels with
# reference counting (slower by that much) rather than failing at their first call.
kernel = numba.njit(cache=True, **({"_nrt": False} if hasattr(numba.core.cpu.CPUTargetOptions, "_nrt") else {}))


def key_caches_on(namespace: dict, *modules: ModuleType) -> None:
    """Key the cache of every compiled function of ``namespace`` on ``modules``' source too,
    and on this module's (the compile options).

    numba keys a cached function on its own file only, but it compiles the functions and
    constants it calls into itself: without this, an edit of a module it depends on would
    leave the old code running from the cache. Call it at the end of the module, with
    ``globals()``.
    """
    sources = [Path(__file__)] + [Path(m.__file__) for m in modules]
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sources)).hexdigest()
    for f in list(namespace.values()):
        if isinstance(f, numba.core.registry.CPUDispatcher) and f.py_func.__module__ == namespace["__name__"]:
            index = f._cache._cache_file
            index._source_stamp = (index._source_stamp, digest)
