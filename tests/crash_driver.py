"""Run ``3d43d`` in a subprocess that kills itself at a chosen point, for the resume-after-a-kill tests.

Polling the output folder from the test and killing "soon after" the first object races the
run: on a loaded machine the poll can miss the window and the run finishes (or reaches a count
the test did not expect). This driver places the kill inside the run instead, so the state it
leaves is the same every time::

    python tests/crash_driver.py write:N  render ...     # SIGKILL in the middle of object N+1's
                                                          # write (view 0 written, nothing renamed)
    python tests/crash_driver.py result:N dataset make ...  # SIGKILL the whole process group (the
                                                          # spawned workers too) when the parent
                                                          # receives its N-th object result

``result:N`` needs the caller to start the driver in a session of its own (``start_new_session``).
"""

from __future__ import annotations

import os
import signal
import sys


def _kill_inside_write(after: int) -> None:
    """Kill this process while it writes its ``after + 1``-th object folder (serial render)."""
    from render import layout, writer

    original = writer.write_render_outputs
    calls = [0]

    def write_render_outputs(result, folder, *args, **kwargs):
        calls[0] += 1
        if calls[0] <= after:
            return original(result, folder, *args, **kwargs)
        for kind in layout.VIEW_FILES:
            (folder / kind).mkdir(parents=True, exist_ok=True)
        writer.write_view(folder, result, 0)
        os.kill(os.getpid(), signal.SIGKILL)

    writer.write_render_outputs = write_render_outputs


def _kill_group_at_result(count: int) -> None:
    """Kill the process group when the parent of a worker pool receives its ``count``-th result."""
    from core import workers

    original = workers.run_in_workers

    def run_in_workers(init, work, items, n_workers, on_result, *args, **kwargs):
        seen = [0]

        def counting(index, result):
            on_result(index, result)
            seen[0] += 1
            if seen[0] >= count:
                os.killpg(os.getpgid(0), signal.SIGKILL)

        return original(init, work, items, n_workers, counting, *args, **kwargs)

    workers.run_in_workers = run_in_workers  # before core.batch imports it


def main(argv: list[str]) -> int:
    mode, _, number = argv[0].partition(":")
    {"write": _kill_inside_write, "result": _kill_group_at_result}[mode](int(number))
    from pipelines.cli import main as cli_main

    return cli_main(argv[1:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
