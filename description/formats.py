"""The IC's number formats: one source for the gateware, the bit-true models, the firmware,
the register map and the reports.

Positions are encoder counts after x4 decoding; speeds are counts per speed-loop period;
duties are PWM carrier counts (their format depends on the carrier, see
:class:`description.plan.PWMPlan`); currents are ADC counts; lengths on the IK's bus are mm.
"""

from .fixed import Q, UQ


__all__ = [
    "POSITION_FORMAT", "SPEED_REF_FORMAT", "SPEED_FORMAT", "CURRENT_FORMAT", "ADC_BITS",
    "GAIN_FORMAT", "LENGTH_FORMAT", "ANGLE_IO_BITS", "ANGLE_FORMAT", "COUNTS_WIDTH",
    "ILLEGAL_COUNT_WIDTH", "WATCHDOG_FORMAT", "FERR_LIMIT_FORMAT", "TRIP_TIME_FORMAT",
    "OC_LIMIT_FORMAT", "GATE_ORDER", "LEG_STATES",
]

#: Encoder position and position command: counts after x4 decoding.
POSITION_FORMAT = Q(31, 0)
#: Speed reference of the speed loop: counts per speed-loop period, 8 fraction bits.
SPEED_REF_FORMAT = Q(15, 8)
#: Speed estimate as read on the bus: whole counts per speed-loop period.
SPEED_FORMAT = Q(15, 0)
#: Bits of the signed current ADC (one sample per axis).
ADC_BITS = 12
#: Sampled motor current (ADC counts of a signed ``ADC_BITS`` converter).
CURRENT_FORMAT = Q(ADC_BITS - 1, 0)
#: Every loop gain register: UQ4.12, 0 ... 15.9998.
GAIN_FORMAT = UQ(4, 12)
#: Target coordinates of the IK unit, mm.
LENGTH_FORMAT = Q(15, 16)
#: Angles at the IK unit's ports and on the bus: one turn = 2**ANGLE_IO_BITS.
ANGLE_IO_BITS = 32
#: Binary angle on the bus (deg = raw * 360 / 2**32).
ANGLE_FORMAT = Q(ANGLE_IO_BITS - 1, 0)
#: Width of the IK unit's joint targets in encoder counts.
COUNTS_WIDTH = 32
#: Width of the saturating illegal-transition counter of a QEP.
ILLEGAL_COUNT_WIDTH = 16
#: Watchdog time (global WDOG_TIME): clock cycles, 0 = watchdog off (335 ms at 50 MHz).
WATCHDOG_FORMAT = UQ(24, 0)
#: Following-error limit (axis FERR_LIMIT): encoder counts, 0 = trip off.
FERR_LIMIT_FORMAT = UQ(24, 0)
#: Time of a trip condition before it trips (axis FERR_TIME, STALL_TIME): position-loop
#: ticks, 0 ... 255.
TRIP_TIME_FORMAT = UQ(8, 0)
#: Overcurrent limit (axis OC_LIMIT, current-loop ICs): ADC counts of the current's
#: magnitude, 0 = trip off.
OC_LIMIT_FORMAT = UQ(ADC_BITS - 1, 0)

#: The four gates of one axis's H bridge, in bit order of the IC's ``gates`` (four bits per
#: axis): leg A high and low side, leg B high and low side.
GATE_ORDER = ("a_hi", "a_lo", "b_hi", "b_lo")
#: Switch state of one leg, indexed by ``hi + 2 * lo`` of its two gate bits (the harness
#: counts the cycles of each).
LEG_STATES = ("off", "high", "low", "shoot_through")
