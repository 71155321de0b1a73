"""The first lines of every executable: a Ctrl-C while Python imports ends it quietly.

An executable spends its first second or two importing (numpy, scipy, rclpy) before it
can install its own SIGINT handler (:func:`regen_graph.stop.init`); a signal then gave a
``KeyboardInterrupt`` traceback from deep inside an import (seen when ``ros2 launch``
stops a graph whose recorder failed at once). Each package's ``start`` module points its
console scripts here: the import of the executable's module runs with SIGINT and SIGTERM
ending the process at once, with nothing printed and the exit code a stop gives it later
(0 for the nodes and tools that run until stopped, 130 for ``simulate``).
"""

from __future__ import annotations

import importlib
import os
import signal
from collections.abc import Callable
from types import FrameType

SIGNALS = (signal.SIGINT, signal.SIGTERM)


def entry(module: str, stopped_code: int = 0) -> Callable[[], int]:
    """The console-script function of ``module.main``, quiet on a stop while it imports.

    Args:
        module: The module that holds ``main()``.
        stopped_code: The exit code of a stop during the import.
    """

    def main() -> int:
        def stopped(signum: int, frame: FrameType | None) -> None:
            del signum, frame
            os._exit(stopped_code)

        previous = {sig: signal.getsignal(sig) for sig in SIGNALS}
        for sig in SIGNALS:
            signal.signal(sig, stopped)
        try:
            run = importlib.import_module(module).main
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        code: int = run()
        return code

    main.__doc__ = f"Run ``{module}.main()`` (see :mod:`regen_graph.startup`)."
    return main
