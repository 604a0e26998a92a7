"""One spring-damper shaft of the drive (component FMU of the ``three_inertia_drive`` system)."""
