"""The Van der Pol oscillator of the Modelica Reference FMUs (modelica/Reference-FMUs, model ``VanDerPol``:
der(x0) = x1, der(x1) = mu ((1 - x0^2) x1) - x0, mu = 1, x0(0) = 2, x1(0) = 0; the equations only, written
here as a pythonfmu Co-Simulation slave, FMI 2.0) with a process-noise input ``w`` on der(x1). Build it with
``python scenarios/examples/build_oscillator_fmu.py --model vanderpol``. Each doStep integrates with its own
RK4 (10 steps), the inputs held over the step; the initial state is set through the parameters x0_start and
x1_start (pythonfmu outputs carry no start value).
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

_RK4_STEPS = 10


class VanDerPol(Fmi2Slave):
    author = "dcukf example"
    description = "Van der Pol oscillator (the Reference FMU's equations; pythonfmu, FMI 2.0 Co-Simulation)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mu, self.x0_start, self.x1_start = 1.0, 2.0, 0.0
        self.x0, self.x1, self.w = 2.0, 0.0, 0.0
        for name in ("x0", "x1"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))
        self.register_variable(Real("w", causality=Fmi2Causality.input))
        for name in ("mu", "x0_start", "x1_start"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))

    def exit_initialization_mode(self):
        self.x0, self.x1 = self.x0_start, self.x1_start

    def _f(self, a, b):
        return b, self.mu * ((1.0 - a * a) * b) - a + self.w

    def do_step(self, current_time, step_size):
        h = step_size / _RK4_STEPS
        a, b = self.x0, self.x1
        for _ in range(_RK4_STEPS):
            k1 = self._f(a, b)
            k2 = self._f(a + 0.5 * h * k1[0], b + 0.5 * h * k1[1])
            k3 = self._f(a + 0.5 * h * k2[0], b + 0.5 * h * k2[1])
            k4 = self._f(a + h * k3[0], b + h * k3[1])
            a += h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            b += h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        self.x0, self.x1 = a, b
        return True
