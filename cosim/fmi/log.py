"""The FMU logger sink: one FMI 2 logger callback for all instances, keeping each
instance's newest messages so an error can quote the FMU's own words."""
from __future__ import annotations

import ctypes
from collections import deque

from fmpy.fmi2 import defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")


def status_name(status: int) -> str:
    return STATUS[status] if 0 <= status < len(STATUS) else str(status)


class LogSink:
    """One FMI logger for all instances; keeps the newest messages per instance."""

    def __init__(self, keep: int = 40):
        self._messages: dict[str, deque[str]] = {}
        self._keep = keep
        self.callbacks = fmi2CallbackFunctions()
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
        self._messages.setdefault(instance, deque(maxlen=self._keep)).append(f"[{status_name(status)}] {text}")

    def recent(self, instance: str) -> list[str]:
        return list(self._messages.get(instance, ()))

    def clear(self, instance: str) -> None:
        """Forget an instance's messages (a new instance of the same name starts clean)."""
        self._messages.pop(instance, None)


LOG = LogSink()
