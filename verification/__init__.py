"""Verification components for cocotb testbenches of the IC's generated Verilog
(``motion-ic verilog`` writes ``motion_ic.v``).

* :class:`AvalonMaster`: register reads and writes over the ``bus__*`` ports, by address or
  by name from the register map (``await bus.write_reg("axis0.CTRL", enable=1,
  mode="duty")``), with the IC's bus timing.
* :class:`QuadratureEncoder`: drives one axis's A/B/Z pins to a count at a rate, with
  glitches and illegal transitions for testing the glitch filter and ``ILLEGAL_COUNT``.
* :class:`GateMonitor`: measures one axis's carrier period, dead band and on-time on the
  ``gates`` outputs and catches shoot-through; ``check(dead_time=64, period=2778)``.
* :class:`Registers`: the register map by name (addresses, fields, signedness), no simulator.

The package reads the register map from :mod:`description` and needs cocotb, not Amaranth.
``examples/testbench/`` is a whole testbench built from these parts.
"""

from .avalon import AvalonMaster, BusTimeout
from .encoder import GRAY_UP, QuadratureEncoder, encoder_walk
from .gates import SWITCHES, GateMonitor, GateTrace, LegTrace
from .registers import RegisterInfo, Registers


__all__ = ["AvalonMaster", "BusTimeout", "QuadratureEncoder", "GRAY_UP", "encoder_walk",
           "GateMonitor", "GateTrace", "LegTrace", "SWITCHES", "Registers", "RegisterInfo"]
