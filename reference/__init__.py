"""Float references, written apart from the gateware on purpose: the closed-form forward and
inverse kinematics (:mod:`reference.kinematics`) and the float64 controller cascade
(:mod:`reference.float_controller`) that the fixed-point IC is measured against.

It imports only :mod:`description`.
"""
