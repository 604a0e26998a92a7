"""The three-inertia drive split into components (issue 23): an inertia FMU and a shaft FMU, composed three
and two times by the SSP system ``three_inertia_drive.ssd`` into the plant of ``plants/three_inertia``."""
