"""The settings of ``3d43d view`` (its flags are generated from :class:`ViewerConfig`)."""

from __future__ import annotations

from dataclasses import dataclass

from core.configs import require


@dataclass
class ViewerConfig:
    """How ``3d43d view PATH`` serves (or exports) what PATH holds."""

    port: int = 8080
    """TCP port of the viewer's web page."""
    host: str = "127.0.0.1"
    """Address to listen on; the default is loopback only (anything else shares an unauthenticated viewer)."""
    export: str = ""
    """Write the scene of the first object as one self-contained HTML file here, and exit (no server)."""
    data: str = ""
    """Data set root of an evaluation folder (its ground truth and input views; a study folder knows its own)."""
    max_faces: int = 200_000
    """Meshes with more faces are decimated to this many for display (the panel says so)."""
    max_points: int = 5_000
    """Occupancy points and surface samples are subsampled to at most this many for display."""
    texture_size: int = 256
    """Longest side of a camera frustum's image texture (larger images are shrunk for display)."""

    def __post_init__(self) -> None:
        require(0 <= self.port < 65536, f"port must be 0..65535, got {self.port}")
        require(self.max_faces > 0 and self.max_points >= 0 and self.texture_size > 0,
                "max_faces and texture_size must be > 0, max_points >= 0")
