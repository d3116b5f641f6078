"""The compiled sequential core of fusion (numba): one module per stage of a tick.

Importing this package first makes numba's on-disk cache of every compiled module of
``skelfuse.fusion`` match the current sources (:func:`~skelfuse.fusion.kernel.cache.
refresh`): numba would otherwise go on running a caller's cached code after an edit to a
helper in another file; numba's saves of them are made exclusive across processes, so two
processes can compile at once. It then lets skelfuse's compiled functions leave their
callees' optimisation and machine code to the function Python calls (:mod:`~skelfuse.
fusion.kernel.linking`), which compiles the call tree once instead of once per level. Every compiled
module imports this package before its first call (``particles`` and ``observe`` import
kernel modules; ``draws`` is imported by ``particles``).
"""

from . import cache as _cache
from . import linking as _linking

_cache.refresh()
_cache.lock_saves()
_linking.install()
