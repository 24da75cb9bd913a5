"""Configure Warp before anything initialises it.

Warp compiles kernels on first use and caches the binaries. warphop keeps that cache inside the
checkout (``.cache/warp``, git-ignored) so a clean clone compiles once and every later process,
test and CI step reuses it. ``WARPHOP_KERNEL_CACHE`` overrides the folder. When warphop runs from an
installed wheel (no checkout around it) Warp's own default cache is used.
"""

from __future__ import annotations

import os
from pathlib import Path


def project_root() -> Path | None:
    """The source checkout that holds this package, or None for an installed wheel."""
    here = Path(__file__).resolve().parent.parent
    return here if (here / "pyproject.toml").is_file() and (here / "kernels").is_dir() else None


def configure_warp() -> None:
    import warp as wp

    cache = os.environ.get("WARPHOP_KERNEL_CACHE")
    if not cache:
        root = project_root()
        if root is not None:
            cache = str(root / ".cache" / "warp")
    if cache:  # takes effect when wp.init() runs (first launch or explicit init)
        wp.config.kernel_cache_dir = cache
    if os.environ.get("WARPHOP_WARP_VERBOSE", "0") != "1":
        wp.config.log_level = wp.LOG_WARNING
