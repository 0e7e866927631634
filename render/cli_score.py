"""``3d43d score MESH --views ...``: the reprojection score of a mesh (see render/cli_refine.py)."""

from render.cli_refine import SCORE_HELP as HELP
from render.cli_refine import add_score_arguments as add_arguments
from render.cli_refine import run_score as run

__all__ = ["HELP", "add_arguments", "run"]
