"""Progress as plain lines, for a job whose output is not a terminal (``make demo > log``).

rich's bar draws nothing until the end when it is not on a terminal; a long job then
looks dead. :class:`PlainProgress` takes the bar's calls (``add_task``, ``update``,
``advance``, ``start``, ``stop``, a ``with`` block) and writes one line per step, and a
line at least every :data:`HEARTBEAT_S` while a step runs.
"""

from __future__ import annotations

import threading
import time

#: The longest a log goes without a line while a job runs (seconds).
HEARTBEAT_S = 30.0


class PlainProgress:
    """One task's progress as lines on ``console`` (a rich Console)."""

    def __init__(self, console, heartbeat_s: float = HEARTBEAT_S):
        self.console = console
        self.heartbeat_s = heartbeat_s
        self.state = {"description": "", "completed": 0, "total": None}
        self._t0 = time.monotonic()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def add_task(self, description: str, total=None) -> int:
        self.state.update(description=description, total=total)
        return 0

    def update(self, task: int, *, description: str | None = None, completed=None,
               total=None) -> None:
        changed = description is not None and description != self.state["description"]
        for key, value in (("description", description), ("completed", completed),
                           ("total", total)):
            if value is not None:
                self.state[key] = value
        if changed:
            self._line()

    def advance(self, task: int, n: int = 1) -> None:
        self.state["completed"] += n

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._beat, daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def __enter__(self) -> PlainProgress:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def _beat(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            self._line()

    def _line(self) -> None:
        s = self.state
        done = f"{s['completed']}/{s['total']}" if s["total"] else f"{s['completed']}"
        elapsed = time.strftime("%H:%M:%S", time.gmtime(time.monotonic() - self._t0))
        with self._lock:
            self.console.print(f"[{elapsed}] {done} {s['description']}", soft_wrap=True)
