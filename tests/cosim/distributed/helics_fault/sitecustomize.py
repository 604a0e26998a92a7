"""Test-only fault injection for the HELICS engine, loaded by every Python process started with this folder
on PYTHONPATH: with DCUKF_TEST_HELICS_FAULT = "NAME:TICK:MODE" the filter federate NAME, on reaching tick
TICK, either dies at once like a crashed process (MODE ``exit``: os._exit) or raises (MODE ``raise``).
dcukf itself holds no fault-injection code."""

import os

_FAULT = os.environ.get("DCUKF_TEST_HELICS_FAULT")
if _FAULT:
    from dcukf.cosim.distributed import nodes

    _name, _tick, _mode = _FAULT.split(":")
    _start = nodes.FilterFederate._start_tick

    def _faulty_start(self, n, walls):
        if self.name == _name and n == int(_tick):
            if _mode == "exit":
                os._exit(70)
            raise RuntimeError(f"injected fault at tick {n}")
        return _start(self, n, walls)

    nodes.FilterFederate._start_tick = _faulty_start
