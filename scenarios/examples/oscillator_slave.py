"""A damped oscillator written as a pythonfmu Co-Simulation slave (FMI 2.0): the "third-party" plant of the
``oscillator.toml`` example. Build it with ``python scenarios/examples/build_oscillator_fmu.py``.

    dp/dt = v
    dv/dt = -omega^2 p - 2 zeta omega v + force + w        [m/s^2]

p [m], v [m/s]; ``force`` a known input (per unit mass), ``w`` the process-noise input; ``dist`` = sqrt(p^2 + d^2)
the range to a beacon at height d [m] (a nonlinear output). Each doStep integrates with its own RK4 (10 steps),
the inputs held over the step. pythonfmu outputs carry no start value, so the initial state is given through
the parameters ``p0`` and ``v0`` (the scenario names them in ``plant.initial_state``).
"""

import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

_RK4_STEPS = 10


class Oscillator(Fmi2Slave):
    author = "dcukf example"
    description = "Damped oscillator with a range output (pythonfmu, FMI 2.0 Co-Simulation)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.omega, self.zeta, self.d = 2.0, 0.1, 1.0
        self.p0, self.v0 = 1.0, 0.0
        self.p, self.v = self.p0, self.v0
        self.force, self.w = 0.0, 0.0
        for name in ("p", "v"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))
        self.register_variable(Real("dist", causality=Fmi2Causality.output, getter=lambda: math.hypot(self.p, self.d)))
        for name in ("force", "w"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        for name in ("omega", "zeta", "d", "p0", "v0"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))

    def exit_initialization_mode(self):
        self.p, self.v = self.p0, self.v0

    def _accel(self, p, v):
        return -(self.omega**2) * p - 2.0 * self.zeta * self.omega * v + self.force + self.w

    def do_step(self, current_time, step_size):
        h = step_size / _RK4_STEPS
        p, v = self.p, self.v
        for _ in range(_RK4_STEPS):
            k1p, k1v = v, self._accel(p, v)
            k2p, k2v = v + 0.5 * h * k1v, self._accel(p + 0.5 * h * k1p, v + 0.5 * h * k1v)
            k3p, k3v = v + 0.5 * h * k2v, self._accel(p + 0.5 * h * k2p, v + 0.5 * h * k2v)
            k4p, k4v = v + h * k3v, self._accel(p + h * k3p, v + h * k3v)
            p += h / 6.0 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)
            v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        self.p, self.v = p, v
        return True
