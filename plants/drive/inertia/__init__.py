"""One rotating inertia of the drive (component FMU of the ``three_inertia_drive`` system)."""
