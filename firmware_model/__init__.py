"""The Nios-II side of the system in Python: the IC driver (through the register-map
description only), the trajectory planner and the scenarios."""
