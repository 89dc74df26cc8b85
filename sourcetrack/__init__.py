"""sourcetrack: reproduce and extend active marine-pollution source tracking studies."""

__version__ = "0.1.0"

from sourcetrack.kernel_cache import drop_stale_kernel_caches

# Before any kernel is loaded: numba's cache must not serve code compiled from other sources
# than these (it checks only each function's own file; sourcetrack/kernel_cache.py).
drop_stale_kernel_caches()
