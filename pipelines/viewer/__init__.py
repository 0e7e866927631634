"""``3d43d view``: look at what the toolkit writes, in 3D, in a browser (viser).

* :mod:`.config`: :class:`ViewerConfig` (the command's flags).
* :mod:`.content`: what one object shows (:class:`ObjectContent`: cameras, meshes, points,
  metrics) and the readers of an object folder (cameras.json, images, mesh, point files).
* :mod:`.evaluation`: evaluation and study folders (saved meshes, objects.csv rows).
* :mod:`.sources`: what PATH is (object folder, data set, evaluation or study folder, a mesh);
  each source lists its objects and loads one at a time.
* :mod:`.scene`: draws an :class:`ObjectContent` into a viser server, with its panel.
* :mod:`.app`: the server's life (port checks, Ctrl-C) and the static HTML export.

Every frame is ours (docs/conventions.md): the normalized object frame, +y up, OpenCV cameras.
viser and trimesh are imported here lazily, so ``3d43d --help`` stays fast.
"""
