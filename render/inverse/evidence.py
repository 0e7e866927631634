"""What a refinement (or a score) may read of the views: one name, one place.

``--inputs`` of ``3d43d refine`` / ``score`` / ``reconstruct --refine`` and the refinement variants
of evaluations and studies (``[evaluation.refine] variants``) are the same names:

=================== ============================================================================
``rgb``             the images only: masks derived from them (alpha, the known background, or the
                    image border) and the photometric term; no mask or depth file is read
``sil``             exact masks (mask files, ``mask_path``, alpha or ``--mask-background`` keying)
``sil+depth``       exact masks and the views' depth (RGB-D)
``sil+depth-noisy`` exact masks and the views' depth with the sensor noise model applied
                    (:mod:`render.inverse.depth_noise`), seeded like the view choice
=================== ============================================================================

Any of them with ``+poses`` appended also corrects the camera poses (view 0 is the reference).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from core.errors import InputError

#: The evidence names without ``+poses``, richest last.
BASES = ("rgb", "sil", "sil+depth", "sil+depth-noisy")
POSES_SUFFIX = "+poses"
#: Every name :meth:`Evidence.parse` takes.
NAMES = BASES + tuple(base + POSES_SUFFIX for base in BASES)

#: What each base name reads: (masks from, photometric term, depth).
_READS: dict[str, tuple[str, bool, str]] = {
    "rgb": ("images", True, "none"),
    "sil": ("files", False, "none"),
    "sil+depth": ("files", False, "exact"),
    "sil+depth-noisy": ("files", False, "noisy"),
}


@dataclass(frozen=True)
class Evidence:
    """The evidence of one refinement variant (:data:`NAMES`)."""

    masks: Literal["images", "files"]
    """"images": derived from the images (:mod:`render.inverse.masks`); "files": the exact masks."""
    photometric: bool
    """Compare colour renders with the images (:mod:`render.inverse.photometric`)."""
    depth: Literal["none", "exact", "noisy"]
    """The views' depth: not read, as stored, or with the sensor noise model applied."""
    poses: bool = False
    """Correct the camera poses too."""

    @classmethod
    def parse(cls, name: str) -> "Evidence":
        """The evidence called ``name``; InputError (one line, the choices) for any other."""
        base, poses = (name[: -len(POSES_SUFFIX)], True) if name.endswith(POSES_SUFFIX) else (name, False)
        if base not in _READS:
            raise InputError(f"unknown inputs {name!r} (choose from {', '.join(NAMES)})")
        masks, photometric, depth = _READS[base]
        return cls(masks, photometric, depth, poses)  # type: ignore[arg-type]

    @property
    def name(self) -> str:
        base = next(b for b, reads in _READS.items() if reads == (self.masks, self.photometric, self.depth))
        return base + (POSES_SUFFIX if self.poses else "")

    @property
    def uses_depth(self) -> bool:
        return self.depth != "none"

    @property
    def sees(self) -> str:
        """What a refinement with this evidence sees of the views, as every table beside the paper
        says it: "RGB only", "RGB + exact masks", "RGB + exact masks + noisy depth" (+ "poses corrected")."""
        parts = ["RGB only" if self.masks == "images" else "RGB + exact masks"]
        if self.uses_depth:
            parts.append(f"{self.depth} depth")
        return " + ".join(parts) + (", poses corrected" if self.poses else "")


#: What the unrefined models (and the paper's) see.
MODEL_SEES = "RGB only"


def richest(has_depth: bool, poses: bool = False) -> Evidence:
    """The default evidence of views that have (or lack) depth: exact masks, and depth when there is."""
    return Evidence.parse(("sil+depth" if has_depth else "sil") + (POSES_SUFFIX if poses else ""))


#: The RefineConfig fields the evidence sets (so no command offers them as flags of their own).
SWITCHES = ("use_depth", "poses.enabled", "photometric.enabled")


def configure(settings, evidence: Evidence):
    """``settings`` (a :class:`render.inverse.refine.RefineConfig`) with the switches of ``evidence``:
    the depth term, pose correction and the photometric term."""
    from dataclasses import replace

    return replace(settings, use_depth=evidence.uses_depth,
                   poses=replace(settings.poses, enabled=evidence.poses),
                   photometric=replace(settings.photometric, enabled=evidence.photometric))
