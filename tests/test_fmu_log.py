"""The FMU log sink (cosim/fmi/log.py) and what an FmuError quotes of it: only an instance's
warnings and errors, first lines, the newest few; the whole log goes to the open file."""
from __future__ import annotations

from cosim.fmi import FmuError
from cosim.fmi.log import LogSink


def test_errors_quote_the_newest_warnings_and_errors_first_lines_only(tmp_path):
    sink = LogSink(keep=3, callbacks=False)   # never a second FMI logger in a process
    with sink.to_file(tmp_path / "fmu.log") as path:
        for k in range(40):
            sink.add("a", 0, f"fmi2DoStep {k}")
        sink.add("a", 1, "odd parameter")
        sink.add("b", 3, "not mine")
        sink.add("a", 3, "ValueError: bad\nTraceback (most recent call last):\n  File x")
        sink.add("a", 4, "fatal one")
        sink.add("a", 3, "last one")
        assert sink.path == path
        err = FmuError("a", 1.5, "doStep returned ERROR", sink.problems("a"), sink.path)
    assert sink.path is None
    assert str(err).splitlines() == [
        "FMU instance 'a' at t = 1.5 s: doStep returned ERROR",
        "  FMU warnings and errors:",
        "    (the newest 3 of 4 warnings and errors)",
        "    [ERROR] ValueError: bad (+2 lines)",
        "    [FATAL] fatal one",
        "    [ERROR] last one",
        f"  whole FMU log: {path}"]
    lines = path.read_text().splitlines()
    assert lines[:2] == ["a [OK] fmi2DoStep 0", "a [OK] fmi2DoStep 1"] and "b [ERROR] not mine" in lines
    assert len(lines) == 40 + 5 + 2            # every message, the traceback's lines included
    sink.clear("a")
    assert sink.problems("a") == [] and sink.problems("b") == ["[ERROR] not mine"]


def test_without_a_file_an_error_names_none():
    sink = LogSink(callbacks=False)
    sink.add("a", 0, "chatter")
    err = FmuError("a", None, "instantiate failed", sink.problems("a"), None)
    assert str(err) == "FMU instance 'a': instantiate failed"
