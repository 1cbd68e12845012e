"""Process CPU accounting shared by the whole-run benchmarks (demo, replication)."""

from __future__ import annotations


def cpu_seconds() -> tuple[float, float]:
    """CPU seconds (user + system) of this process and of its live worker processes."""
    import psutil

    me = psutil.Process()
    mine = me.cpu_times()
    workers = 0.0
    for child in me.children(recursive=True):
        try:
            t = child.cpu_times()
        except psutil.NoSuchProcess:
            continue
        workers += t.user + t.system
    return mine.user + mine.system, workers
