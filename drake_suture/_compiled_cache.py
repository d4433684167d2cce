"""numba's on-disk cache, kept honest about the other files a compiled function is built from.

numba keys a cached function on its own source file only (its path, size and modification
time). The compiled modules of this package compile in functions and constants of other
modules (the MTM law on the chain model, the follower on the PSM's compiled IK, which freezes
the DH table of :mod:`drake_suture.kinematics.psm`): edited, those would leave a stale compiled
copy in the cache. :func:`drop_stale` is called by each such module when it is imported: it
keeps, beside the module's cache files, a digest of the files it depends on, and removes the
module's cache files when the digest changes, so that numba compiles afresh.
"""

from __future__ import annotations

import hashlib
from pathlib import Path


def drop_stale(module_file: str, dependencies: tuple[str, ...]) -> None:
    """Removes ``module_file``'s numba cache files (``__pycache__/<stem>.*.nbi|nbc``) when the
    contents of ``dependencies`` (paths) changed since they were written. A cache folder that
    cannot be written (a read-only installation: numba then caches elsewhere) is left alone."""
    module = Path(module_file)
    cache = module.parent / "__pycache__"
    digest = hashlib.sha256()
    for path in dependencies:
        digest.update(Path(path).read_bytes())
    stamp = digest.hexdigest()
    marker = cache / f"{module.stem}.dependencies"
    try:
        if marker.read_text() == stamp:
            return
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for stale in (*cache.glob(f"{module.stem}.*.nbi"), *cache.glob(f"{module.stem}.*.nbc")):
            stale.unlink()
        marker.write_text(stamp)
    except OSError:
        return


__all__ = ["drop_stale"]
