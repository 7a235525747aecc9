"""What a run drives: one object that owns the FMU instances' master and the network.

`cosim.run` builds exactly one driver per run, writes run.json once (the driver's network
is up when it is built, so `endpoint` is known before the run starts), then calls
setup(), run() and, whatever happened, close().  Two implementations:

- `InProcessDriver`: the in-process Master (cosim.engine.master) and an InProcessNetwork;
- `cosim.engine.distributed.DistributedMaster`: FMU instances in `cpf node` processes.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping, Protocol, runtime_checkable

from network.auth import Intrusions
from network.inprocess import InProcessNetwork

from .master import Master, MasterOptions
from .system import System


@runtime_checkable
class Driver(Protocol):
    endpoint: str         # Zenoh endpoint where the run can be watched (cpf monitor)
    steps_done: int       # completed macro steps (doSteps), up to date after run() raised
    last_exchanged: int   # last step whose values went to the network (-1: none)
    intrusions: Intrusions   # samples refused: not signed with the run key (network/auth.py)
    terminated: object    # an FMU's request to end the run (cosim.fmi.FmuTerminated), or None

    def describe(self) -> Mapping[str, object]:
        """What run.json says about where the run happens, besides the endpoint."""
        ...

    def setup(self) -> None:
        """Instantiate and initialise every FMU (and, distributed, join the nodes)."""
        ...

    def run(self) -> int:
        """Every step of the grid; returns steps_done.  Raises KeyboardInterrupt at a step
        boundary after request_stop(); the recorder keeps every row written."""
        ...

    def request_stop(self) -> None:
        """Stop at the next step boundary; safe from a signal handler."""
        ...

    def close(self) -> None:
        """Free the instances and the network, also after a failure; idempotent."""
        ...


class InProcessDriver:
    """The Master stepping FMUs in this process, its messages through the Zenoh emulator."""

    def __init__(self, system: System, options: MasterOptions, network: InProcessNetwork, recorder,
                 models: Mapping[Path, object] | None = None):
        self.network = network
        self.master = Master(system, options, network, recorder, models=models)
        self._closed = False

    @property
    def endpoint(self) -> str:
        return self.network.endpoint

    @property
    def intrusions(self) -> Intrusions:
        return self.network.intrusions

    @property
    def steps_done(self) -> int:
        return self.master.steps_done

    @property
    def terminated(self):
        return self.master.terminated

    @property
    def last_exchanged(self) -> int:
        return self.master.last_exchanged

    def describe(self) -> Mapping[str, object]:
        return {"network_sessions": self.network.sessions}

    def setup(self) -> None:
        self.master.setup()

    def run(self) -> int:
        try:
            steps = self.master.run()
        except BaseException:
            try:  # log the messages already sent, but never mask the real error
                self.network.drain(self.master.last_exchanged, timeout=2.0)
            except Exception:
                pass
            raise
        self.network.drain(self.master.last_exchanged)   # every sent message into network.csv
        return steps

    def request_stop(self) -> None:
        self.master.request_stop()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.master.close()
        finally:
            self.network.close()
