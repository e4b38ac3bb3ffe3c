"""What every layer of motion-ic reads and none of them owns: the robot descriptions and
their loader, the fixed-point formats and their integer arithmetic, the IC's plans (clock,
rates, widths, latencies) and its register map; the project's exception base
(:mod:`.errors`) and the field validator of its TOML files (:mod:`.tables`).

This package imports no other package of the project, and nothing here needs Amaranth at
import: the gateware (:mod:`hdl`), the plant, the float references and the firmware model all
stand on it.
"""
