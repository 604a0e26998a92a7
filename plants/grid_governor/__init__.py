"""The IEEE 14-bus swing equations as an SSP system with machine 1's governor as its own FMU (issue 23): the
``grid`` component (``power_grid_14`` with an input for machine 1's governor power) and the ``governor``
component (a first-order droop governor and turbine), composed by ``power_grid_14_governor.ssd``."""
