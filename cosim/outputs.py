"""What a closed-loop run leaves behind: the trace, its figures and its summary.

The trace has one row per position-loop tick. Time 0 is the position tick that takes the
trajectory's first sample, the start of the motion; the trajectory's sample ``j`` is the
command of the tick at ``j / pos_hz``. Row ``i`` is written by the firmware just before the
tick that follows the row's ``t_s`` (on the IC from :data:`cosim.run.FIRMWARE_LEAD` cycles
plus one co-simulation quantum to FIRMWARE_LEAD cycles before it; for the float controller
within the quantum before it): it holds the command of the tick at ``t_s`` and what was read
at ``t_read_s``, about one position period (1.31 ms at the default loop rates) later. So
``cmd`` and ``pos`` of a row are the IC's command and position registers as the loop sees
them at its next tick, and the command at the instant of the reading lies between the row's
and the next row's (:func:`command_at` interpolates it). The columns (``traces.csv``):

========================  ==================================================================
``t_s``                   time of the tick whose command the row holds, s since the motion
                          started (negative while settling)
``t_read_s``              instant of the row's readout, s, same time base: the plant's
                          state below is the one at this instant; the IC's registers are
                          read over the next few bus cycles (two per register)
``cmd_J<i>``              position command of the tick at ``t_s`` (the POS_CMD register at
                          the reading), encoder counts
``pos_J<i>``              the IC's POSITION register at ``t_read_s``, counts
``speed_J<i>``            the IC's speed estimate at ``t_read_s``, counts per speed-loop
                          period
``duty_J<i>``             duty applied by the IC at ``t_read_s``, PWM counts
                          (``+/- duty_max``)
``q_J<i>``                plant joint position at ``t_read_s``, deg (mm for a prismatic
                          joint)
``current_J<i>``          plant motor current at ``t_read_s``, A
``x_cmd_mm`` ...          commanded tool point of the tick at ``t_s``, mm (the Cartesian
                          command, or the float FK of ``cmd``)
``x_mm`` ...              tool point of ``q`` (at ``t_read_s``) through the float FK, mm
========================  ==================================================================

Encoder counts are those of the IC's quadrature decoder after x4 decoding:
``encoder_counts_per_rev`` per motor revolution (the robot description), times the gear
ratio per joint revolution (RV-M1: 80,000, 136,000, 88,000, 68,400, 41,800 for J1..J5).

The summary (:func:`summarize`) counts the rows from ``t_s = 0`` on: the motion and the
hold after it, not the settling before it. Its joint errors are ``cmd - pos`` of a row, the
following error the position loop acts on at its next tick. Its Cartesian tracking error is
measured at the instant of the reading: the tool point at ``t_read_s`` against the commanded
tool point interpolated to ``t_read_s``; the error against the row's own command, one tick
old, is kept as ``max_cartesian_error_vs_tick_command_mm``. The path deviation is the
distance of the tool point to the chain of commanded points (the polyline through ``x_cmd``
of the rows counted), wherever along it. Both leave out the last row, read after the last
command the trace holds.
"""

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reference import kinematics


__all__ = ["Trace", "write_trace", "summarize", "rise_times", "write_plots", "path_deviation",
           "command_at"]


@dataclass
class Trace:
    """Rows of a run, appended at every position tick (see the module docstring)."""

    robot: object
    t: list = field(default_factory=list)
    t_read: list = field(default_factory=list)
    cmd: list = field(default_factory=list)
    pos: list = field(default_factory=list)
    speed: list = field(default_factory=list)
    duty: list = field(default_factory=list)
    q: list = field(default_factory=list)
    current: list = field(default_factory=list)
    xyz_cmd: list = field(default_factory=list)

    def append(self, *, t, t_read, cmd, pos, speed, duty, q, current, xyz_cmd):
        self.t.append(t)
        self.t_read.append(float(t_read))
        self.cmd.append(np.asarray(cmd, dtype=float))
        self.pos.append(np.asarray(pos, dtype=float))
        self.speed.append(np.asarray(speed, dtype=float))
        self.duty.append(np.asarray(duty, dtype=float))
        self.q.append(np.asarray(q, dtype=float).copy())
        self.current.append(np.asarray(current, dtype=float).copy())
        self.xyz_cmd.append(np.asarray(xyz_cmd, dtype=float))

    def __len__(self):
        return len(self.t)

    def arrays(self):
        """The trace as arrays (time along rows, axes along columns); tool points in mm."""
        out = {name: np.array(getattr(self, name)) for name in
               ("t", "t_read", "cmd", "pos", "speed", "duty", "q", "current", "xyz_cmd")}
        out["xyz"] = kinematics.tool_position(self.robot, out["q"]) * 1e3 if len(self) else \
            np.zeros((0, 3))
        return out


def _joint_units(robot):
    return [(j.name, j.kind == "revolute") for j in robot.joints]


def write_trace(trace, path):
    """Write ``traces.csv``; returns its path."""
    path = Path(path)
    a = trace.arrays()
    names = [name for name, _ in _joint_units(trace.robot)]
    header = ["t_s", "t_read_s"]
    for prefix in ("cmd", "pos", "speed", "duty", "q", "current"):
        header += [f"{prefix}_{name}" for name in names]
    header += ["x_cmd_mm", "y_cmd_mm", "z_cmd_mm", "x_mm", "y_mm", "z_mm"]
    scale = np.array([180 / math.pi if revolute else 1e3 for _, revolute in
                      _joint_units(trace.robot)])
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for k in range(len(trace)):
            writer.writerow([f"{a['t'][k]:.6f}", f"{a['t_read'][k]:.8f}", *(f"{v:.0f}" for v in a["cmd"][k]),
                             *(f"{v:.0f}" for v in a["pos"][k]),
                             *(f"{v:.0f}" for v in a["speed"][k]),
                             *(f"{v:.3f}" for v in a["duty"][k]),
                             *(f"{v:.6f}" for v in a["q"][k] * scale),
                             *(f"{v:.5f}" for v in a["current"][k]),
                             *(f"{v:.4f}" for v in a["xyz_cmd"][k]),
                             *(f"{v:.4f}" for v in a["xyz"][k])])
    return path


def rise_times(t, command, response):
    """10-90 % rise time of every step of ``command`` (one joint), s, in order.

    A step is a change of the command between two samples; the rise is measured on the
    response from the sample of the step until the next step.
    """
    t, command, response = map(np.asarray, (t, command, response))
    steps = np.flatnonzero(np.diff(command) != 0) + 1
    out = []
    for i, k in enumerate(steps):
        end = steps[i + 1] if i + 1 < len(steps) else len(t)
        b = command[k]
        start = response[k - 1]
        lo, hi = start + 0.1 * (b - start), start + 0.9 * (b - start)
        seg = response[k:end]
        sign = np.sign(b - start)
        above_lo = np.flatnonzero(sign * (seg - lo) >= 0)
        above_hi = np.flatnonzero(sign * (seg - hi) >= 0)
        if not above_lo.size or not above_hi.size:
            out.append(float("nan"))
            continue
        out.append(float(t[k + above_hi[0]] - t[k + above_lo[0]]))
    return out


def path_deviation(points, path):
    """Distance of every point (k, 3) to the polyline ``path`` (m, 3), same units."""
    points, path = np.asarray(points, float), np.asarray(path, float)
    if len(path) < 2:
        return np.linalg.norm(points - path[:1], axis=1) if len(path) else np.zeros(len(points))
    a, b = path[:-1], path[1:]
    ab = b - a
    length2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    out = np.empty(len(points))
    for start in range(0, len(points), 256):
        p = points[start:start + 256, None, :]
        u = np.clip(np.einsum("kij,ij->ki", p - a, ab) / length2, 0.0, 1.0)
        nearest = a + u[..., None] * ab
        out[start:start + 256] = np.min(np.linalg.norm(p - nearest, axis=2), axis=1)
    return out


def command_at(times, t, points):
    """A command sampled at the instants ``t``, linearly interpolated at ``times``.

    Parameters
    ----------
    times : array-like, shape (n,)
        Instants to evaluate at, s, each within ``[t[0], t[-1]]``.
    t : array-like, shape (m,)
        Sample instants, s, increasing (the command holds its sample ``k`` from ``t[k]`` and
        moves linearly to the next: the planner's Cartesian paths and joint profiles
        between position ticks).
    points : array-like, shape (m, d)
        The samples.

    Returns
    -------
    numpy.ndarray, shape (n, d)

    Raises
    ------
    ValueError
        If an instant lies outside the samples (the command there is not known), or the
        shapes disagree.
    """
    times, t, points = (np.asarray(x, float) for x in (times, t, points))
    if t.ndim != 1 or points.ndim != 2 or len(points) != len(t) or not len(t):
        raise ValueError(f"t and points must be (m,) and (m, d) with m >= 1, not shapes "
                         f"{t.shape} and {points.shape}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be increasing")
    outside = (times < t[0]) | (times > t[-1])
    if outside.any():
        bad = times[np.argmax(outside)]
        raise ValueError(f"times must lie within the samples ({t[0]:g} to {t[-1]:g} s), "
                         f"not {bad:g}")
    return np.column_stack([np.interp(times, t, points[:, c]) for c in range(points.shape[1])])


def summarize(trace, *, moving_only=True):
    """Tracking figures of a run (the rows and instants each is taken at: the module
    docstring).

    Parameters
    ----------
    trace : Trace
    moving_only : bool
        Count the rows from ``t_s = 0`` on (the motion and the hold after it); False: every
        row, the settling too.

    Returns
    -------
    dict
        ``joints``: per joint the max/RMS of ``cmd - pos`` in counts and the max in deg
        (mm); ``max_cartesian_error_mm``, ``rms_cartesian_error_mm``: tool point against
        the commanded tool point at the instant of the reading; the same against the
        command of the row's tick (one position period older),
        ``max_cartesian_error_vs_tick_command_mm`` and ``rms_..._vs_tick_command_mm``;
        ``max_path_deviation_mm``: tool point against the chain of commanded points.
    """
    a = trace.arrays()
    t = a["t"]
    keep = t >= 0 if moving_only else np.ones(len(t), bool)
    err = a["cmd"][keep] - a["pos"][keep]
    counts_per_unit = np.array([j.counts_per_joint_unit for j in trace.robot.joints])
    unit_scale = np.array([180 / math.pi if revolute else 1e3 for _, revolute in
                           _joint_units(trace.robot)])
    # At the reading instant: the rows whose reading falls before the trace's last command.
    now = keep & (a["t_read"] <= t[-1]) & (a["t_read"] >= t[0]) if len(t) else keep
    at_reading = command_at(a["t_read"][now], t, a["xyz_cmd"]) if now.any() else \
        np.zeros((0, 3))
    cart = np.linalg.norm(a["xyz"][now] - at_reading, axis=1)
    tick = np.linalg.norm(a["xyz"][keep] - a["xyz_cmd"][keep], axis=1)
    joints = []
    for i, (name, revolute) in enumerate(_joint_units(trace.robot)):
        e = err[:, i]
        joints.append({
            "name": name,
            "max_error_counts": float(np.max(np.abs(e))) if e.size else 0.0,
            "rms_error_counts": float(np.sqrt(np.mean(e ** 2))) if e.size else 0.0,
            "max_error_" + ("deg" if revolute else "mm"):
                float(np.max(np.abs(e)) / counts_per_unit[i] * unit_scale[i]) if e.size else 0.0,
        })
    deviation = path_deviation(a["xyz"][now], a["xyz_cmd"][keep])

    def peak(x):
        return float(x.max()) if x.size else 0.0

    def rms(x):
        return float(np.sqrt(np.mean(x ** 2))) if x.size else 0.0

    return {
        "joints": joints,
        "max_cartesian_error_mm": peak(cart),
        "rms_cartesian_error_mm": rms(cart),
        "max_cartesian_error_vs_tick_command_mm": peak(tick),
        "rms_cartesian_error_vs_tick_command_mm": rms(tick),
        "max_path_deviation_mm": peak(deviation),
    }


def write_plots(trace, out_dir, *, title):
    """PNG figures of a run; returns the paths written."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    a = trace.arrays()
    t = a["t"]
    names = [name for name, _ in _joint_units(trace.robot)]
    n = len(names)
    written = []

    def save(fig, name):
        path = out_dir / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    panels = (("joints.png", "position, counts", [("cmd", "command"), ("pos", "actual")]),
              ("speed.png", "speed, counts/speed period", [("speed", "estimate")]),
              ("current.png", "motor current, A", [("current", "plant")]),
              ("duty.png", "duty, PWM counts", [("duty", "IC")]))
    for filename, ylabel, series in panels:
        fig, axes = plt.subplots(n, 1, figsize=(8, 1.8 * n + 0.6), sharex=True, squeeze=False)
        for i, ax in enumerate(axes[:, 0]):
            for key, label in series:
                ax.plot(t, a[key][:, i], label=label, lw=1)
            ax.set_ylabel(names[i])
            ax.grid(alpha=0.3)
        axes[0, 0].set_title(f"{title}: {ylabel}")
        axes[0, 0].legend(loc="upper right", fontsize=8)
        axes[-1, 0].set_xlabel("time, s")
        fig.tight_layout()
        save(fig, filename)

    # The path of the motion itself (the settling before it is in the time plots).
    moving = t >= 0
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*a["xyz_cmd"][moving].T, label="command", lw=1.5)
    ax.plot(*a["xyz"][moving].T, label="actual", lw=1, ls="--")
    # One scale on all three axes, so the path keeps its shape; the error figure shows the
    # deviations magnified.
    both = np.concatenate([a["xyz_cmd"][moving], a["xyz"][moving]]) if moving.any() else \
        a["xyz_cmd"]
    if len(both):
        centre = (both.max(axis=0) + both.min(axis=0)) / 2
        half = max(float(np.max(both.max(axis=0) - both.min(axis=0))) / 2, 1.0)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_xlabel("x, mm")
    ax.set_ylabel("y, mm")
    ax.set_zlabel("z, mm")
    ax.set_title(f"{title}: tool path")
    ax.legend()
    fig.tight_layout()
    save(fig, "path3d.png")

    # The error at the instant of each reading, as the summary measures it.
    now = (a["t_read"] >= t[0]) & (a["t_read"] <= t[-1]) if len(t) else np.zeros(0, bool)
    at_reading = command_at(a["t_read"][now], t, a["xyz_cmd"]) if now.any() else \
        np.zeros((0, 3))
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for k, axis_name in enumerate("xyz"):
        ax.plot(a["t_read"][now], a["xyz"][now, k] - at_reading[:, k],
                label=f"{axis_name} error", lw=1)
    ax.set_xlabel("time of the reading, s")
    ax.set_ylabel("tracking error, mm")
    ax.set_title(f"{title}: Cartesian tracking error")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save(fig, "error.png")
    return written
