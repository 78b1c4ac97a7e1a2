"""Pure control core of the bilateral impedance teleoperation (Sharifi et al. 2018).

Nothing in this package does I/O, starts threads or reads a wall clock: impedance models (8)-(9),
their tuning (Sec. 3.2-3.3), robot dynamics on Pinocchio (Eqs. 1-7), the BRAIC laws (10)-(16),
the adaptation laws (22) and (24), the DFR baseline, config models and the wire schema.
"""
