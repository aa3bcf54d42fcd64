"""What a job may use, checked before it starts: memory and the sizes that need it.

Every size a user gives (angles, pixels, realizations, bins) multiplies into memory or
disk; a job compares what it will hold with :func:`memory_available` (and the disk's free
space) and refuses, with one line naming the option or field, before any work, instead of
being killed by the kernel or raising ``MemoryError`` half way.
"""

from __future__ import annotations

import os
from pathlib import Path

from sunstrip.datasets.files import DatasetError

#: The share of the memory available that a job may plan to use (the rest: the others).
MEMORY_SHARE = 0.8


def memory_available() -> tuple[int | None, int | None]:
    """(bytes the machine can still give all processes, bytes one process may still map)
    from /proc/meminfo's MemAvailable, a cgroup v2 memory.max and RLIMIT_AS; None where
    not known or not limited."""
    shared = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    shared = int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit != "max":
            used = int(Path("/sys/fs/cgroup/memory.current").read_text())
            room = max(0, int(limit) - used)
            shared = room if shared is None else min(shared, room)
    except (OSError, ValueError):
        pass
    per_process = None
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
        if soft != resource.RLIM_INFINITY:
            with open("/proc/self/statm") as f:
                mapped = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
            per_process = max(0, soft - mapped)
    except (ImportError, OSError, ValueError, IndexError):
        pass
    return shared, per_process


def check_memory(need_bytes: int, what: str) -> None:
    """Refuse, with one line starting with ``what`` (the option or field and its value),
    a job that would hold ``need_bytes`` at once where the memory available is less."""
    shared, per_process = memory_available()
    rooms = [r for r in (shared, per_process) if r is not None]
    if rooms and need_bytes > MEMORY_SHARE * min(rooms):
        raise DatasetError(f"{what} needs {need_bytes / 2**30:.3g} GiB of memory at once; "
                           f"{min(rooms) / 2**30:.3g} GiB is available")
