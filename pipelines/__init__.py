"""reachnav: robust visual-navigation supervision from Hamilton-Jacobi reachability."""

from pipelines.kernel_cache import use_source_keyed_cache

use_source_keyed_cache()  # before any kernel is compiled: see kernel_cache
