"""Warp kernels of warphop (installed as ``warphop.kernels``): @wp.kernel / @wp.func only."""
