"""Infrastructure shared by every package: typed configs and the CLI flags made from them
(:mod:`core.configs`), one-line input errors (:mod:`core.errors`), atomic writes and output locks
(:mod:`core.atomic`), and process pools for per-object work (:mod:`core.workers`).

Nothing here knows about rendering, models or studies; ``render``, ``recon`` and ``pipelines``
import it, never the other way round.
"""
