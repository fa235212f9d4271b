"""FMI co-simulation, both ways (the `fmi` extra: `pip install 'boomsim[fmi]'`, i.e. pythonfmu, pythonfmu3 and
FMPy).

    boomsim fmu export scenarios/paper_boom_50lb.toml --out arm.fmu     the plant of a scenario as an FMU
                                                                         (FMI 2.0; --fmi-version 3: FMI 3.0)
    [control] controller = "fmu:path/to/controller.fmu"                  an FMU as a boomsim controller

One set of variable names serves both directions (`interface`), so a plant FMU's outputs connect to a
controller FMU's inputs by name, and back:

    sensors.<cylinder>.q_rad, .p_head_Pa, .p_rod_Pa; sensors.supply.p_Pa   what the rig's computer reads
    <joint>.u_v1_V .. <joint>.u_v5_V   (or <joint>.u_spool_V)               the valve commands
    reference.<joint>.q_rad, .qd_rad_s, .qdd_rad_s2                         the task's reference (controllers)
    signals.<column>                                                        the plant's true state and energy
                                                                            ledger, as signals.parquet names them

The FMUs embed Python (pythonfmu, pythonfmu3): the machine that loads one needs Python with boomsim installed.
"""
