"""Waiting in graph tests for what other processes do."""

import time


def wait_until(condition, timeout: float, what: str, spin=None) -> None:
    """Returns once ``condition()`` holds; fails naming ``what`` after ``timeout`` s.

    ``spin(until, timeout=...)``, if given, runs the test's own node between the checks.
    """
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        if spin is None:
            time.sleep(0.05)
        else:
            spin(lambda: False, timeout=0.05)
