"""Interactive browser viewer (``warphop view``) built on viser; see docs/viewer.md.

Only :mod:`warphop.viewer.app` imports viser, so the geometry, live-hopper and playback helpers
work without the ``view`` extra.
"""

from __future__ import annotations

__all__ = ["Viewer", "ViewerConfig"]


def __getattr__(name):
    if name in __all__:
        from warphop.viewer import app

        return getattr(app, name)
    raise AttributeError(name)
