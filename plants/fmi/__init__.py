"""The one FMI layer of dcukf: read an FMU's model description (``catalogue``) and run instances of it
(``instance``): FMI 2.0 and 3.0, Co-Simulation and Model Exchange, through fmpy.

- ``read_catalogue(path) -> Catalogue``: variables (name, value reference, type, causality, variability,
  start, unit), continuous states and derivatives, interfaces, event indicators, FMI version, platforms.
- ``open_fmu(path) -> FmuFile`` (context manager): the catalogue plus the extracted binaries;
  ``FmuFile.instantiate('cs' | 'me', name) -> FmuInstance``; ``FmuFile.refs(names) -> Refs`` for the per-step
  calls ``set_reals`` / ``get_reals`` / ``do_step`` / ``derivatives`` / ``outputs``.
"""

from dcukf.plants.fmi.catalogue import Catalogue, Derivative, Interface, Variable, read_catalogue
from dcukf.plants.fmi.instance import FmuFile, FmuInstance, FmuMessage, Refs, open_fmu

__all__ = [
    "Catalogue",
    "Derivative",
    "Interface",
    "Variable",
    "read_catalogue",
    "FmuFile",
    "FmuInstance",
    "FmuMessage",
    "Refs",
    "open_fmu",
]
