"""Floating-point robot plant: DC servo drives, gears, H-bridge inverters, encoders and the
rigid-body dynamics of the arm, integrated with fixed-step RK4 (adaptive reference for checks).

Modules: :mod:`plant.plant` (the integrated model and its step), :mod:`plant.arm`
(Pinocchio model: ``D(q)``, ``H``, ``G``, energy), :mod:`plant.motor` (one DC motor),
:mod:`plant.inverter` (H bridge), :mod:`plant.encoder` (quadrature encoder),
:mod:`plant.integrate` (RK4 and the adaptive reference), :mod:`plant.kernel` (the compiled
per-axis equations), :mod:`plant.articulated` (the arm's articulated-body algorithm compiled
with them, so that a whole RK4 step is one call). Its wall-time benchmark is
:mod:`cosim.bench.plant`.

One co-simulation quantum, as the harness drives it::

    from description.robot import load_robot
    from plant.inverter import BridgeCounts, LegCounts
    from plant.plant import Plant

    plant = Plant(load_robot("rvm1"))            # starts at the robot's home pose
    counts = [BridgeCounts(a=LegCounts(top=300, bottom=136, off=64),
                           b=LegCounts(top=0, bottom=436, off=64))] * plant.dof
    result = plant.step_counts(10e-6, counts)    # cycles per switch state, per leg
    result.state.theta_m                         # motor angles at the end, rad
    result.state.current                         # armature currents, A
    result.edges[0].times                        # J1's encoder edges in the quantum, s

or, with the bridge voltages already averaged, ``plant.step(10e-6, v_bridge)``.
Importing the package itself loads nothing heavy; :mod:`plant.plant` loads Pinocchio.
"""
