"""The one timing helper of the benchmark scripts."""

import time


def best_of(f, repeat=5):
    """(best wall time in seconds over `repeat` calls of f, the last result)."""
    t_best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        t_best = min(t_best, time.perf_counter() - t)
    return t_best, out
