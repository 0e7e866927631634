"""Shared test helpers of the reconstruction tests: the analytic data sets of tests/synthetic.py."""

from synthetic import LOC, SCALE, intrinsics, look_at, make_recon_dataset, write_object  # noqa: F401
