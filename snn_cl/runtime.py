"""CPU thread policy for the learner on a machine it may share (docs/model.md, "Performance").

torch splits each operator over its intra-op (OpenMP) threads, and every parallel region ends in a
barrier.  On a 2-core machine where another process keeps one core busy, one of the learner's two
threads is descheduled for whole scheduler slices while the other waits at the barrier: measured
22.8 steps/s beside one busy-looping process against 120 quiet (2 threads), while one thread kept
84 of 97.  So the right thread count depends on what else runs, and it can change during a run.

:func:`adapt_threads` (called once per step by the loops that step a detector,
:func:`snn_cl.learn.run_learning` / ``learn_sequence`` and ``test_sequence``; not by
``ContinualDetector.step``, which leaves the process's threads alone) measures, about
once a second, how much CPU the *other* processes used (the machine's busy time from ``/proc/stat``
minus this process's own CPU time) and sets torch's intra-op threads to the cores left free:
``clamp(floor(cpus - others + 0.25), 1, max_threads)``.  It goes down at once and up only after two
windows in a row agree (a short burst elsewhere does not make it oscillate).  The thread count does
not change any result: the network's kernels give the same bits on 1 and 2 threads (tested in
``tests/test_speed_paths.py``).

The policy is on by default and steps aside for an explicit choice: ``OMP_NUM_THREADS``,
``MKL_NUM_THREADS`` or ``SNN_CL_THREADS=<n>`` in the environment, a call of :func:`set_threads`, or a
``torch.set_num_threads`` made outside this module (noticed at the next step) all turn it off.
``SNN_CL_THREADS=auto`` (or unset) keeps it on.  Where ``/proc/stat`` does not exist it does nothing.

A loop of your own that steps a detector: call ``adapt_threads()`` before each ``step`` to follow
the machine's load, or ``set_threads(n)`` once.
"""

from __future__ import annotations

import math
import os
import time

import torch

__all__ = [
    "adapt_threads",
    "set_threads",
    "use_thread_policy",
    "thread_policy_active",
    "ThreadPolicy",
    "others_cpu_cores",
    "machine_busy_seconds",
    "available_memory_bytes",
]

_IMPORT_THREADS = torch.get_num_threads()
#: seconds between two measurements of the machine's load
INTERVAL_S = 1.0
#: seconds of the one measurement made before the first step
FIRST_WINDOW_S = 0.1
#: a core counts as free when the others leave at least 1 - HEADROOM of it
HEADROOM = 0.25


def available_memory_bytes() -> int | None:
    """Memory this process may still use without swapping: ``MemAvailable`` of /proc/meminfo (Linux),
    else the machine's physical memory, None when neither is known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def machine_busy_seconds() -> tuple[float, int] | None:
    """(CPU-seconds the machine has been busy, all cores, number of CPUs) from /proc/stat, or None."""
    try:
        with open("/proc/stat") as f:
            lines = f.read().splitlines()
    except OSError:
        return None
    fields = [int(v) for v in lines[0].split()[1:9]]
    n_cpus = sum(1 for line in lines[1:] if line.startswith("cpu") and line[3:4].isdigit())
    idle = fields[3] + fields[4]  # idle + iowait
    return (sum(fields) - idle) / os.sysconf("SC_CLK_TCK"), max(n_cpus, 1)


def others_cpu_cores(window_s: float = 0.5) -> float | None:
    """Cores' worth of CPU the other processes use, measured over ``window_s`` (None without /proc/stat)."""
    first = machine_busy_seconds()
    if first is None:
        return None
    own, t0 = time.process_time(), time.perf_counter()
    time.sleep(window_s)
    busy, _ = machine_busy_seconds()
    return max(0.0, (busy - first[0]) - (time.process_time() - own)) / (time.perf_counter() - t0)


class ThreadPolicy:
    """Chooses torch's intra-op thread count from the measured load (see module docstring).

    Args:
        max_threads: the most threads to use (default: torch's thread count when this module was
            imported, i.e. torch's default, the physical cores, unless set before).
        interval_s: seconds between measurements.
        headroom: a core counts as free when others use less than ``headroom`` of it.
    """

    def __init__(self, max_threads: int | None = None, interval_s: float = INTERVAL_S, headroom: float = HEADROOM):
        if max_threads is not None and (
            isinstance(max_threads, bool) or not isinstance(max_threads, int) or max_threads < 1
        ):
            raise ValueError(f"ThreadPolicy: expected max_threads None or an integer >= 1, got {max_threads!r}")
        if not (isinstance(interval_s, (int, float)) and interval_s > 0):
            raise ValueError(f"ThreadPolicy: expected interval_s > 0, got {interval_s!r}")
        if not (isinstance(headroom, (int, float)) and 0 <= headroom < 1):
            raise ValueError(f"ThreadPolicy: expected headroom in [0, 1), got {headroom!r}")
        self.max_threads = max_threads or _IMPORT_THREADS
        self.interval_s, self.headroom = float(interval_s), float(headroom)
        self.threads = torch.get_num_threads()
        self._last = None  # (perf_counter, own CPU s, machine busy s)
        self._up_votes = 0
        self.others = None  # last measurement, cores

    def choose(self, others: float, n_cpus: int) -> int:
        """Threads for ``others`` cores used elsewhere on ``n_cpus`` CPUs."""
        free = math.floor(n_cpus - others + self.headroom)
        return max(1, min(self.max_threads, free))

    def tick(self) -> int:
        """Measure (at most once per ``interval_s``) and apply; returns the thread count in use."""
        now = time.perf_counter()
        if self._last is not None and now - self._last[0] < self.interval_s:
            return self.threads
        sample = machine_busy_seconds()
        if sample is None:
            return self.threads
        busy, n_cpus = sample
        own = time.process_time()
        if self._last is None:
            # first call: no window yet; measure one of 0.1 s (once; the load average would count
            # this process's own work before its first step)
            self.others = others_cpu_cores(FIRST_WINDOW_S)
            target = self.choose(self.others, n_cpus)
            busy, own, now = machine_busy_seconds()[0], time.process_time(), time.perf_counter()
        else:
            t0, own0, busy0 = self._last
            self.others = max(0.0, (busy - busy0) - (own - own0)) / (now - t0)
            target = self.choose(self.others, n_cpus)
        self._last = (now, own, busy)
        if target < self.threads:
            self._apply(target)
        elif target > self.threads:
            self._up_votes += 1
            if self._up_votes >= 2:
                self._apply(target)
        else:
            self._up_votes = 0
        return self.threads

    def _apply(self, threads: int) -> None:
        self._up_votes = 0
        if threads != torch.get_num_threads():
            torch.set_num_threads(threads)
        self.threads = threads


def _explicit_in_environment() -> int | None:
    """The thread count fixed by the environment, or None (policy allowed)."""
    value = os.environ.get("SNN_CL_THREADS", "auto").strip().lower()
    if value not in ("", "auto"):
        if not value.isdigit() or int(value) < 1:
            raise ValueError(f"SNN_CL_THREADS: expected 'auto' or an integer >= 1, got {value!r}")
        return int(value)
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        if os.environ.get(name):
            return torch.get_num_threads()
    return None


_policy: ThreadPolicy | None = None
_enabled: bool | None = None  # None: not decided yet (decided at the first adapt_threads)
_threads_seen = torch.get_num_threads()  # what torch had when this module was imported / last set here


def set_threads(n: int) -> None:
    """Fix torch's intra-op threads to ``n`` and turn the policy off; the BLAS and OpenMP pools of
    numpy, scipy and scikit-learn (DBSCAN, the scorer's linear algebra) are limited to ``n`` too
    (:func:`threadpoolctl.threadpool_limits`), so ``threads=1`` jobs side by side do not oversubscribe."""
    global _enabled, _threads_seen
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"set_threads: expected an integer >= 1, got {n!r}")
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=n)
    torch.set_num_threads(n)
    _enabled, _threads_seen = False, n


def use_thread_policy(max_threads: int | None = None) -> ThreadPolicy:
    """Turn the policy on (again), e.g. after :func:`set_threads`; returns it."""
    global _enabled, _policy
    if _policy is None or (max_threads is not None and _policy.max_threads != max_threads):
        _policy = ThreadPolicy(max_threads)
    _policy._apply(_policy.threads)  # its own choice again, whatever was set meanwhile
    _enabled = True
    return _policy


def thread_policy_active() -> bool:
    """Whether :func:`adapt_threads` chooses the thread count (decided at its first call)."""
    return bool(_enabled)


def adapt_threads() -> int:
    """Once per step of a loop: let the policy choose the thread count (cheap; measures ~once a second)."""
    global _enabled
    if _enabled is None:
        fixed = _explicit_in_environment()
        if fixed is not None:
            torch.set_num_threads(fixed)
            _enabled = False
        elif torch.get_num_threads() != _threads_seen:
            _enabled = False  # torch.set_num_threads was called by the user: respect it
        else:
            use_thread_policy()
    if not _enabled:
        return torch.get_num_threads()
    if _policy.threads != torch.get_num_threads():
        _enabled = False  # someone called torch.set_num_threads during the run: respect it
        return torch.get_num_threads()
    return _policy.tick()
