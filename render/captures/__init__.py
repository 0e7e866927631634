"""Captures made elsewhere, imported as object folders (``3d43d import``; docs/captures.md).

* :mod:`render.captures.capture`: what an importer reads (:class:`Capture`: images, lenses, poses
  in the capture's own frame, sparse points) and the masks beside it;
* :mod:`render.captures.colmap` (COLMAP binary / text models through pycolmap) and
  :mod:`render.captures.transforms` (nerfstudio ``transforms.json``, NeRF-synthetic
  ``transforms_*.json``): the readers;
* :mod:`render.captures.undistort`: lenses resampled to a square-pixel pinhole camera;
* :mod:`render.captures.normalization`: the similarity from the capture's frame to the normalized
  object frame (visual hull of the masks, or sparse points; up from the cameras), and
  ``normalization.json``;
* :mod:`render.captures.frames`: meshes and cameras written back in the capture's frame
  (``reconstruct`` / ``refine --frame``);
* :mod:`render.captures.importer` / :mod:`render.captures.cli_import`: the object folder and the command.
"""
