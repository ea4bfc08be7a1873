"""A task wrapper that blocks forever, deaf to signals, on a given object (for the timeout test)."""

from __future__ import annotations

import signal
import time


def stuck_in_native(arg):
    task, victim = arg
    if task.name == victim:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})  # as inside one long C call
        while True:
            time.sleep(0.05)
    from qdgset.pipeline.tasks import run_object

    return run_object(task)
