"""``3d43d demo``: a small unseen-categories study on the built-in procedural shapes with a refinement row (~12 min on 2 cores)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipelines.cli_study import add_study_arguments, run_study_file

HELP = "the main job on built-in data: a small unseen-categories study, ending with its report"

DEMO_STUDY = Path(__file__).resolve().parents[1] / "studies" / "demo.toml"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_study_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from core.errors import InputError

    if not DEMO_STUDY.is_file():
        raise InputError("the demo study file is missing from this checkout", DEMO_STUDY)
    return run_study_file(DEMO_STUDY, args)
