"""Stokeslet sums: the far field of the single layer (MODEL.md section 4).

``cpu`` holds the Numba kernels for all CPU cores and their direct NumPy twins.
"""

from .cpu import stokeslet_sum, stokeslet_sum_direct

__all__ = ["stokeslet_sum", "stokeslet_sum_direct"]
