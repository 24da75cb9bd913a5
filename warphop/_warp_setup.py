"""Configure Warp before anything initialises it.

Warp compiles kernels on first use and caches the binaries. warphop keeps that cache inside the
checkout (``.cache/warp``, git-ignored) so a clean clone compiles once and every later process,
test and CI step reuses it. ``WARPHOP_KERNEL_CACHE`` overrides the folder. When warphop runs from an
installed wheel (no checkout around it) Warp's own default cache is used.

``import warphop`` does not import Warp (the command line prints its help without it):
:func:`configure_warp_on_import` configures Warp right after its first import, wherever that happens.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import os
import sys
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


class _ConfigureAfterImport(importlib.abc.MetaPathFinder):
    """Finds ``warp`` through the other finders and runs :func:`configure_warp` once its module
    has executed (before any caller can launch a kernel); leaves ``sys.meta_path`` then. A lookup
    that imports nothing (``importlib.util.find_spec("warp")``) leaves it in place."""

    def __init__(self):
        self._busy = False

    def find_spec(self, name, path=None, target=None):
        if name != "warp" or self._busy:
            return None
        self._busy = True
        try:
            spec = importlib.util.find_spec(name)
        finally:
            self._busy = False
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_configure(module):
            exec_module(module)
            if self in sys.meta_path:
                sys.meta_path.remove(self)
            configure_warp()

        spec.loader.exec_module = exec_then_configure
        return spec


def configure_warp_on_import() -> None:
    """Configure Warp now if it is imported already, else right after its first import."""
    if "warp" in sys.modules:
        configure_warp()
    elif not any(isinstance(f, _ConfigureAfterImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _ConfigureAfterImport())
