"""Shared test helpers of the reconstruction tests: the analytic data sets of tests/synthetic.py."""

from synthetic import LOC, SCALE, intrinsics, look_at, make_recon_dataset, write_object  # noqa: F401


def stop_before_step(trainer, stop: int) -> None:
    """Make ``trainer.run()`` raise KeyboardInterrupt when it reaches step ``stop`` (0-based), as a
    Ctrl-C there would: the checkpoints written before it stay."""
    step_once = trainer.train_step

    def train_step(step: int):
        if step == stop:
            raise KeyboardInterrupt
        return step_once(step)

    trainer.train_step = train_step
