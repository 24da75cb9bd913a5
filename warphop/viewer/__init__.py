"""Interactive browser viewer (``warphop view``) built on viser; see docs/viewer.md.

Only building a :class:`~warphop.viewer.app.Viewer` imports viser, so the geometry, lineup,
live-hopper and playback helpers work without the ``view`` extra.
"""

from __future__ import annotations

__all__ = ["Viewer", "ViewerConfig"]


def __getattr__(name):
    if name in __all__:
        from warphop.viewer import app

        return getattr(app, name)
    raise AttributeError(name)
