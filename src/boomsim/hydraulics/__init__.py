"""Hydraulic components (Hopsan-style: one component, one set of equations, one test).

Resistive components (orifice, cartridge valve, relief valve, pump) compute flows from pressures and hold no
pressure; capacitive ones (cylinder chambers, the supply line) own pressure. `network` wires them into the
implicit pressure update that the co-simulation calls once per MuJoCo step.

Pressures are absolute, in Pa; flows in m^3/s; openings are fractions of full opening (0..1).
"""
