"""The damped oscillator of ``oscillator_slave.py`` as a pythonfmu3 slave exporting FMI 3.0 with both Model
Exchange and Co-Simulation: the plant of the ``oscillator_fmi3.toml`` example, whose filters use the FMU's own
Model Exchange interface (``model.kind = "fmu"``). Build it with
``python scenarios/examples/build_oscillator_fmu.py --fmi 3`` (needs ``pip install pythonfmu3``).

    dp/dt = v
    dv/dt = -omega^2 p - 2 zeta omega v + force + w        [m/s^2]

The continuous states p, v have start values, so the initial state is set on them directly; ``dist`` =
sqrt(p^2 + d^2) is computed whenever it is read, so Model Exchange evaluates it at any state the filter sets.
Co-Simulation steps with its own RK4 (10 steps per doStep), the inputs held over the step.
"""

import math

from pythonfmu3 import CoSimulation, Fmi3Causality, Fmi3Initial, Fmi3SlaveBase, Fmi3Variability, Float64, ModelExchange

_RK4_STEPS = 10


class Oscillator3(Fmi3SlaveBase, ModelExchange, CoSimulation):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.author = "dcukf example"
        self.description = "Damped oscillator with a range output (pythonfmu3, FMI 3.0 ME + CS)"
        self.time = 0.0
        self.omega, self.zeta, self.d = 2.0, 0.1, 1.0
        self.p, self.v = 1.0, 0.0
        self.force, self.w = 0.0, 0.0
        self.register_variable(
            Float64("time", causality=Fmi3Causality.independent, variability=Fmi3Variability.continuous)
        )  # vr 0
        self.register_variable(
            Float64(
                "p",
                causality=Fmi3Causality.output,
                start=1.0,
                variability=Fmi3Variability.continuous,
                initial=Fmi3Initial.exact,
            )
        )  # 1
        self.register_variable(
            Float64(
                "v",
                causality=Fmi3Causality.output,
                start=0.0,
                variability=Fmi3Variability.continuous,
                initial=Fmi3Initial.exact,
            )
        )  # 2
        self.register_variable(
            Float64(
                "der_p",
                causality=Fmi3Causality.local,
                variability=Fmi3Variability.continuous,
                derivative=1,
                getter=lambda: self.v,
            )
        )
        self.register_variable(
            Float64(
                "der_v",
                causality=Fmi3Causality.local,
                variability=Fmi3Variability.continuous,
                derivative=2,
                getter=lambda: self._accel(self.p, self.v),
            )
        )
        self.register_variable(
            Float64(
                "dist",
                causality=Fmi3Causality.output,
                variability=Fmi3Variability.continuous,
                getter=lambda: math.hypot(self.p, self.d),
            )
        )
        for name in ("force", "w"):
            self.register_variable(
                Float64(name, causality=Fmi3Causality.input, start=0.0, variability=Fmi3Variability.continuous)
            )
        for name, value in (("omega", 2.0), ("zeta", 0.1), ("d", 1.0)):
            self.register_variable(
                Float64(name, causality=Fmi3Causality.parameter, start=value, variability=Fmi3Variability.tunable)
            )

    def _accel(self, p, v):
        return -(self.omega**2) * p - 2.0 * self.zeta * self.omega * v + self.force + self.w

    def get_continuous_state_derivatives(self):
        return [self.v, self._accel(self.p, self.v)]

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
        self.time = current_time + step_size
        return True
