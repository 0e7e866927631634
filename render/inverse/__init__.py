"""Inverse rendering: Mitsuba's differentiable renderer checks and refines a mesh against posed views.

The forward renderer (``render/renderer.py``, ``render/scene.py``) makes images from meshes; this
package goes the other way:

* :mod:`render.inverse.evidence` — what a refinement reads of the views (``--inputs``, the variants);
* :mod:`render.inverse.observations` — posed views as evidence (cameras, masks, depth, images);
* :mod:`render.inverse.masks` — soft masks derived from the images (alpha, background, border);
* :mod:`render.inverse.depth_noise` — the depth sensor's noise model of the ``-noisy`` inputs;
* :mod:`render.inverse.diffrender` — differentiable silhouettes and depth of one mesh;
* :mod:`render.inverse.score` — the reprojection score (mask IoU, depth error), no ground truth;
* :mod:`render.inverse.preparation` — the start mesh: components, vertex budget, orientation, remeshing;
* :mod:`render.inverse.refine` — render-and-compare refinement of the shape (and the poses);
* :mod:`render.inverse.poses` — rigid camera corrections;
* ``cli_score`` / ``cli_refine`` / ``cli_views`` — the ``3d43d score`` and ``3d43d refine`` commands.

Camera conventions are converted in one place, :mod:`render.cameras` (docs/conventions.md).
"""
