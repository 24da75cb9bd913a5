"""Settings of the browser viewer (:class:`ViewerConfig`); ``warphop view`` is generated from them.

Imports nothing heavy (no viser, Warp or numpy), so ``warphop view --help`` is fast.
"""

from __future__ import annotations

import dataclasses

__all__ = ["ViewerConfig"]


@dataclasses.dataclass
class ViewerConfig:
    """Settings of :class:`Viewer` (``warphop view`` flags map one to one)."""

    host: str = "127.0.0.1"
    """Interface to bind. The default serves this machine only; ``0.0.0.0`` exposes the viewer
    (and its file-loading controls) to the network."""
    port: int = 8080
    """TCP port of the web page and its websocket."""
    controllers: list[str] | None = None
    """One ``--controller`` spec per hopper; None: :func:`default_lineup` (PPO, PID, tuned PID)."""
    asset: str | None = None
    """USD file of the robot (the shipped asset when None)."""
    device: str = "cpu"
    """Warp device of the simulators."""
    init_pos: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Initial body COM position in every lane [m] (the paper's play protocol, §II-L)."""
    target: tuple[float, float, float] = (0.0, 0.0, 1.3)
    """Initial commanded (x*, y*, apex z*) [m]."""
    lane_spacing: float = 0.9
    """Distance between neighbouring hoppers along world x [m]; each hopper is simulated at the
    origin of its own lane, so all start identically whatever the spacing."""
    window_s: float = 8.0
    """Length of the rolling plot window [s]."""
    render_hz: float = 30.0
    """Scene updates per second sent to the browser."""
    plot_hz: float = 4.0
    """Plot and table updates per second."""
    speed: float = 1.0
    """Initial ratio of simulated to wall-clock time."""
    max_frames_per_tick: int = 25
    """Most 10 ms frames simulated per tick: when the CPU cannot keep up the viewer runs slower
    than requested instead of falling ever further behind."""
    trajectory: str | None = None
    """Open this trajectory file in playback at start."""
    start_paused: bool = False
    """Start with the simulation paused."""
    seed: int = 0
    """Seed of the domain randomisation draws."""
    verbose: bool = False
    """Let viser print its banner and connection log, and show warphop's debug log messages."""
    shadows: bool = True
    """Let the default lights cast shadows (off: cheaper for software-rendered browsers)."""
