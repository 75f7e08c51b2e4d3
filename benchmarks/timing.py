"""What the benchmarks share: one thread per numerical library, phases timed in interleaved rounds,
the machine's load printed beside the figures, and the 2-process control of how free two cores are.

Interleaving (every phase once per round, the same number of rounds each) makes a change in the
load of a shared machine hit every phase alike, so a ratio of two phases of one run means
something even when the absolute times do not. Each phase keeps the wall and CPU time of every
round; scripts report the fastest (least disturbed) or the median, and say which.

Imports nothing beyond the standard library, so ``one_thread_per_library`` can run before numpy.
"""

from __future__ import annotations

import concurrent.futures
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLOSC_NTHREADS")
CONTROL_LOOP = 2_000_000  # iterations of the pure-Python busy loop of the parallelism control


def one_thread_per_library(variables: tuple[str, ...] = THREAD_VARIABLES) -> None:
    """Hold numpy's BLAS, OpenMP and Blosc to one thread unless the caller set them, so "one core"
    means one core. Call before numpy, OpenCV or hdf5plugin start their pools (first import)."""
    for variable in variables:
        os.environ.setdefault(variable, "1")


@dataclass
class Timings:
    """Seconds of every timed round of one phase: wall clock and this process's CPU time."""

    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)

    @property
    def best(self) -> float:
        return min(self.wall)

    @property
    def median(self) -> float:
        return statistics.median(self.wall)

    @property
    def best_cpu(self) -> float:
        return min(self.cpu)

    @property
    def median_cpu(self) -> float:
        return statistics.median(self.cpu)


def interleaved(phases: dict[str, Callable[[], object]], rounds: int, *,
                before: Callable[[], None] | None = None, cores: dict[str, set[int]] | None = None,
                warmup: int = 0, rotate: bool = False) -> dict[str, Timings]:
    """Run every phase once per round, in turn, for ``rounds`` rounds (after ``warmup`` untimed ones).

    ``rotate``: each round starts one phase later, so that no phase always runs first (after the
    previous round's last phase has left the caches and allocator in its own state).

    ``before`` runs untimed ahead of each phase (e.g. removing the last run's output); ``cores``
    pins a phase to those cores while it runs. A phase that returns a float has timed itself
    (leaving out its own set-up) and that is its wall time; its CPU time is the whole call's.
    CPU time counts this process only: meaningful for phases that run in this process.
    """
    timings = {name: Timings() for name in phases}
    allowed = os.sched_getaffinity(0)
    names = list(phases)
    for round_number in range(warmup + rounds):
        shift = round_number % len(names) if rotate else 0
        for name in names[shift:] + names[:shift]:
            run = phases[name]
            if before is not None:
                before()
            os.sched_setaffinity(0, (cores or {}).get(name, allowed))
            try:
                start, start_cpu = time.perf_counter(), time.process_time()
                measured = run()
                wall, cpu = time.perf_counter() - start, time.process_time() - start_cpu
            finally:
                os.sched_setaffinity(0, allowed)
            if round_number >= warmup:
                timings[name].wall.append(measured if isinstance(measured, float) else wall)
                timings[name].cpu.append(cpu)
    return timings


class Load:
    """The 1-minute load average when a benchmark starts and when it prints, for its header line."""

    def __init__(self) -> None:
        self.start = os.getloadavg()[0]

    def note(self) -> str:
        cores = len(os.sched_getaffinity(0))
        return (f"load average (1 min) {self.start:.2f} -> {os.getloadavg()[0]:.2f}, {cores} core(s) "
                "visible: times depend on other load; compare ratios of one run")


def busy_loop(iterations: int = CONTROL_LOOP) -> int:
    """Pure CPU work with no I/O and no shared state: what two processes should do in half the time."""
    total = 0
    for i in range(iterations):
        total += i
    return total


def control_speedup(cores: set[int] | None = None) -> float:
    """How much faster two busy processes finish than one doing both jobs, on ``cores`` now.

    Near 2 on two idle cores; near 1 when other jobs already use them, and then no worker count
    can speed a conversion up either. The workers start untimed: this measures the cores only.
    """
    allowed = os.sched_getaffinity(0)
    os.sched_setaffinity(0, cores or allowed)   # the pool's processes inherit it
    try:
        start = time.perf_counter()
        busy_loop(), busy_loop()
        serial = time.perf_counter() - start
        with concurrent.futures.ProcessPoolExecutor(max_workers=2) as pool:
            list(pool.map(busy_loop, [0, 0]))
            start = time.perf_counter()
            list(pool.map(busy_loop, [CONTROL_LOOP, CONTROL_LOOP]))
            parallel = time.perf_counter() - start
    finally:
        os.sched_setaffinity(0, allowed)
    return serial / parallel
