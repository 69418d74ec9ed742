"""numba compilation whose on-disk cache knows what the compiled code depends on."""

import hashlib
from pathlib import Path
from types import ModuleType

import numba

jit = numba.njit(cache=True)


def key_caches_on(namespace: dict, *modules: ModuleType) -> None:
    """Key the cache of every compiled function of ``namespace`` on ``modules``' source too.

    numba keys a cached function on its own file only, but it compiles the functions and
    constants it calls into itself: without this, an edit of a module it depends on would
    leave the old code running from the cache. Call it at the end of the module, with
    ``globals()``.
    """
    digest = hashlib.sha256(b"".join(Path(m.__file__).read_bytes() for m in modules)).hexdigest()
    for f in list(namespace.values()):
        if isinstance(f, numba.core.registry.CPUDispatcher) and f.py_func.__module__ == namespace["__name__"]:
            index = f._cache._cache_file
            index._source_stamp = (index._source_stamp, digest)
