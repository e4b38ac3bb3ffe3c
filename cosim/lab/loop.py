"""The sampled closed loop of the SCARA studies: a float controller on a float plant.

Every ``sample`` seconds the controller reads the plant's joint state (exact: no encoder,
no delay), and its command is held over the sample (zero-order hold) while the plant
integrates: :class:`plant.torque.TorquePlant` with ``substeps`` RK4 steps for a torque
controller, :class:`plant.plant.Plant` with ``substeps`` RK4 steps for a voltage one
(such as :class:`controllers.drive.TorqueToVoltage`). A controller with
``measures_current = True`` (seed 000's cascade, :class:`controllers.gsis.GsisCascade`)
is also given the armature currents at each tick, as ``current=``.
"""

from dataclasses import dataclass

import numpy as np


__all__ = ["Trace", "simulate"]


@dataclass(frozen=True)
class Trace:
    """One run, sampled at the controller's ticks ``t_k = t_0 + k sample``, k = 0 ... N.

    Attributes
    ----------
    t : numpy.ndarray, shape (N + 1,)
        s.
    q, qd : numpy.ndarray, shape (N + 1, dof)
        Joint positions and speeds (rad or m, per s).
    reference : numpy.ndarray, shape (N + 1, dof)
        The reference position at each tick.
    command : numpy.ndarray, shape (N + 1, dof)
        The controller's command at each tick (N m / N, or V); the last one is not applied.
    torque : numpy.ndarray, shape (N + 1, dof)
        The joint torque asked for: the command itself for a torque controller, the
        adaptor's torque (before its voltage limit) for a voltage one.
    current : numpy.ndarray or None, shape (N + 1, dof)
        Armature currents, A (DC-motor plant only).
    recorded : dict of str to numpy.ndarray, shape (N + 1, dof)
        The controller attributes asked for by ``simulate(record=...)``, read after each
        call.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    reference: np.ndarray
    command: np.ndarray
    torque: np.ndarray
    current: np.ndarray = None
    recorded: dict = None

    @property
    def error(self):
        """``e = q_ref - q`` at every tick, shape (N + 1, dof)."""
        return self.reference - self.q

    @property
    def final_error(self):
        """``e`` at the last tick, shape (dof,)."""
        return self.error[-1]

    @property
    def rms_per_joint(self):
        """Root mean square of ``e`` over the ticks, per joint, shape (dof,)."""
        return np.sqrt(np.mean(self.error ** 2, axis=0))

    @property
    def rms(self):
        """Root mean square of ``e`` over the ticks and the joints together (joint units
        mixed, rad with m)."""
        return float(np.sqrt(np.mean(self.error ** 2)))


def simulate(plant, controller, reference, *, duration, sample, substeps=1, record=()):
    """Run ``controller`` on ``plant`` from the plant's present state for ``duration`` s.

    Parameters
    ----------
    plant : plant.torque.TorquePlant or plant.plant.Plant
        The first for a controller whose ``output`` is ``"torque"``, the second for
        ``"voltage"``.
    controller : controllers.Controller
        A voltage controller also gives the joint torque it asked for as ``torque`` after
        each call, as :class:`controllers.drive.TorqueToVoltage` does.
    reference : callable
        ``reference(t) -> controllers.Reference``.
    duration, sample : float
        Run length and controller period, s; ``duration / sample`` is rounded to whole
        samples.
    substeps : int
        RK4 steps of the plant per sample.
    record : sequence of str
        Controller attributes (arrays of shape (dof,)) to keep at every tick, in
        :attr:`Trace.recorded`.

    Returns
    -------
    Trace
    """
    n = plant.dof
    ticks = int(round(duration / sample))
    torque_plant = controller.output == "torque"
    h = sample / substeps
    t0 = plant.t
    t = t0 + sample * np.arange(ticks + 1)
    q, qd, ref, command, torque = (np.empty((ticks + 1, n)) for _ in range(5))
    current = None if torque_plant else np.empty((ticks + 1, n))
    recorded = {name: np.empty((ticks + 1, n)) for name in record}
    measures_current = getattr(controller, "measures_current", False)
    if torque_plant:
        state = lambda: (plant.q, plant.qd)                    # noqa: E731
    else:
        x = plant.x
        state = lambda: (x[n:2 * n], x[2 * n:])                # noqa: E731
    q[0], qd[0] = state()
    controller.reset(t0, q[0], qd[0])
    for k in range(ticks + 1):
        if k:
            q[k], qd[k] = state()
        r = reference(t[k])
        ref[k] = r.q
        if measures_current:
            u = controller(t[k], q[k], qd[k], r, current=x[:n])
        else:
            u = controller(t[k], q[k], qd[k], r)
        command[k] = u
        for name, values in recorded.items():
            values[k] = getattr(controller, name)
        if torque_plant:
            torque[k] = u
        else:
            torque[k] = controller.torque
            current[k] = x[:n]
        if k == ticks:
            break
        if torque_plant:
            for _ in range(substeps):
                plant.step(h, u)
        else:
            plant.step(sample, u, substeps)
    return Trace(t=t, q=q, qd=qd, reference=ref, command=command, torque=torque,
                 current=current, recorded=recorded)
