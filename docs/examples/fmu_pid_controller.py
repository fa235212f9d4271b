"""A boom PID controller as an FMI 2.0 co-simulation FMU, written without boomsim (as a Simulink or Modelica
user's own controller would be), built with pythonfmu:

    uv run --extra fmi pythonfmu build -f docs/examples/fmu_pid_controller.py -d build/
    uv run boomsim run scenarios/paper_boom_50lb.toml --set 'control.controller="fmu:build/BoomPid.fmu"'

Its variables follow boomsim's FMI names, so boomsim connects them by name: it reads the boom's encoder and
the task's reference, and drives the boom's four-way spool. The law is the built-in "pid" controller's
(`controllers/arc_kernel.py`, the four-way branch): u = kp e + ki int(e) + kv qd_ref, e = q_ref - q, the
integrator running only while |u| < 1, and u (a fraction of the spool's stroke, signed) mapped onto the
spool's command past its overlap with the datasheet's numbers (10 V full stroke, 5 % overlap). It has no
in-position hold: compare it with the built-in one run with `control.pid.modes.hold_band = 0`.
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class BoomPid(Fmi2Slave):
    author = "boomsim example"
    description = "PID on the boom's encoder, driving its four-way spool (boomsim's variable names)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.q, self.q_ref, self.qd_ref = 0.0, 0.0, 0.0
        self.u_spool = 0.0
        self.kp, self.ki, self.kv = 6.5, 30.0, 0.9                     # the built-in pid's defaults
        self.overlap, self.deadband, self.command_max = 0.05, 0.0, 10.0  # the spool's datasheet
        self.direction = 1.0             # +1: extending the cylinder raises the joint angle (the boom)
        self.integral = 0.0
        inputs = (("q", "sensors.boom.q_rad", "boom encoder angle [rad]"),
                  ("q_ref", "reference.boom.q_rad", "boom reference angle [rad]"),
                  ("qd_ref", "reference.boom.qd_rad_s", "boom reference rate [rad/s]"))
        for attr, name, doc in inputs:
            self.register_variable(Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                        description=doc, start=0.0, getter=lambda a=attr: getattr(self, a),
                                        setter=lambda v, a=attr: setattr(self, a, v)), nested=False)
        self.register_variable(Real("boom.u_spool_V", causality=Fmi2Causality.output,
                                    variability=Fmi2Variability.discrete, description="boom spool command [V]",
                                    getter=lambda: self.u_spool), nested=False)
        for attr, doc in (("kp", "proportional gain [1/rad]"), ("ki", "integral gain [1/(rad s)]"),
                          ("kv", "velocity feed-forward [s/rad]"), ("overlap", "spool overlap, fraction of stroke"),
                          ("deadband", "spool command deadband [V]"), ("command_max", "full-stroke command [V]"),
                          ("direction", "+1 or -1: the sign of the cylinder's moment arm")):
            self.register_variable(Real(attr, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        description=doc, start=getattr(self, attr)))

    def do_step(self, current_time, step_size):
        e = self.q_ref - self.q
        u = self.kp * e + self.ki * self.integral + self.kv * self.qd_ref
        if -1.0 < u < 1.0:
            self.integral += step_size * e               # anti-windup: integrate while unsaturated
        u = min(max(u, -1.0), 1.0) * self.direction
        x = abs(u)
        if x == 0.0:
            self.u_spool = 0.0
        else:
            o = max(self.overlap, 0.0)
            v = self.deadband + (o + x * (1.0 - o)) * (self.command_max - self.deadband)
            self.u_spool = v if u > 0.0 else -v
        return True
