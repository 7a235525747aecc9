"""The FMU logger sink: one FMI 2 logger callback for all instances.

Every message goes to the run's log file when one is open (`to_file`: the application opens
`fmu.log` in the output folder), whole, in order, with its instance and status; an error
quotes only an instance's newest warnings and errors (`problems`), first lines only, so a
failure reads in a few lines even when the FMU logs every call.
"""
from __future__ import annotations

import ctypes
import threading
from collections import deque
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, TextIO

from fmpy.fmi2 import defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")
WARNING = 1


def status_name(status: int) -> str:
    return STATUS[status] if 0 <= status < len(STATUS) else str(status)


class LogSink:
    """One FMI logger for all instances: the whole log to a file, the problems in memory."""

    def __init__(self, keep: int = 5, callbacks: bool = True):
        """callbacks: build the FMI callbacks; only the process's one sink (LOG) may: fmpy's
        logger proxy keeps one logger per process, and a second sink's would replace it."""
        self._problems: dict[str, deque[str]] = {}
        self._counts: dict[str, int] = {}
        self._keep = keep
        self._file: TextIO | None = None
        self.path: Path | None = None
        self._lock = threading.Lock()
        self.callbacks = fmi2CallbackFunctions()
        if not callbacks:
            return
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._on_message)
        self.callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self.callbacks.freeMemory = defaultCallbacks.freeMemory
        try:
            from fmpy.logging import addLoggerProxy  # formats the variadic message
            addLoggerProxy(ctypes.byref(self.callbacks))
        except Exception:  # older fmpy: messages arrive unformatted, still useful
            pass

    def _on_message(self, env, instance: bytes, status: int, category: bytes, message: bytes) -> None:
        name = instance.decode("utf-8", "replace") if instance else "?"
        self.add(name, status, message.decode("utf-8", "replace") if message else "")

    def add(self, instance: str, status: int, text: str) -> None:
        with self._lock:
            if self._file is not None:
                self._file.write(f"{instance} [{status_name(status)}] {text}\n")
            if status >= WARNING:
                first, _, rest = text.strip().partition("\n")
                more = f" (+{rest.count(chr(10)) + 1} lines)" if rest else ""
                self._problems.setdefault(instance, deque(maxlen=self._keep)).append(
                    f"[{status_name(status)}] {first}{more}")
                self._counts[instance] = self._counts.get(instance, 0) + 1

    def problems(self, instance: str) -> list[str]:
        """The instance's newest warning and error messages (first lines), oldest first."""
        with self._lock:
            lines = list(self._problems.get(instance, ()))
            count = self._counts.get(instance, 0)
        if count > len(lines):
            lines.insert(0, f"(the newest {len(lines)} of {count} warnings and errors)")
        return lines

    def clear(self, instance: str) -> None:
        """Forget an instance's messages (a new instance of the same name starts clean)."""
        with self._lock:
            self._problems.pop(instance, None)
            self._counts.pop(instance, None)

    def open_file(self, path: Path) -> Path:
        """From now on write every message to `path` (buffered: FMUs that log every call must
        not pay a write per line; complete once close_file() ran)."""
        handle = open(path, "w", encoding="utf-8")
        with self._lock:
            previous, self._file, self.path = self._file, handle, Path(path)
        if previous is not None:
            previous.close()
        return Path(path)

    def close_file(self) -> None:
        with self._lock:
            handle, self._file, self.path = self._file, None, None
        if handle is not None:
            handle.close()

    @contextmanager
    def to_file(self, path: Path) -> Iterator[Path]:
        """open_file(path) for the duration of a block."""
        try:
            yield self.open_file(path)
        finally:
            self.close_file()


LOG = LogSink()
