"""What a closed-loop run leaves behind: the trace, its figures and its summary.

The trace has one row per position-loop tick. Its columns (``traces.csv``):

========================  ==================================================================
``t_s``                   time since the motion started, s (negative while settling)
``cmd_J<i>``              position command written for the tick, encoder counts
``pos_J<i>``              position the IC read (its POSITION register), counts
``speed_J<i>``            the IC's speed estimate, counts per speed-loop period
``duty_J<i>``             duty applied by the IC, PWM counts (``+/- duty_max``)
``q_J<i>``                plant joint position, deg (mm for a prismatic joint)
``current_J<i>``          plant motor current, A
``x_cmd_mm`` ...          commanded tool point, mm (Cartesian command or FK of ``cmd``)
``x_mm`` ...              tool point of the plant's joints through the float FK, mm
========================  ==================================================================
"""

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from reference import kinematics


__all__ = ["Trace", "write_trace", "summarize", "rise_times", "write_plots", "path_deviation"]


@dataclass
class Trace:
    """Rows of a run, appended at every position tick (see the module docstring)."""

    robot: object
    t: list = field(default_factory=list)
    cmd: list = field(default_factory=list)
    pos: list = field(default_factory=list)
    speed: list = field(default_factory=list)
    duty: list = field(default_factory=list)
    q: list = field(default_factory=list)
    current: list = field(default_factory=list)
    xyz_cmd: list = field(default_factory=list)

    def append(self, *, t, cmd, pos, speed, duty, q, current, xyz_cmd):
        self.t.append(t)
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
               ("t", "cmd", "pos", "speed", "duty", "q", "current", "xyz_cmd")}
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
    header = ["t_s"]
    for prefix in ("cmd", "pos", "speed", "duty", "q", "current"):
        header += [f"{prefix}_{name}" for name in names]
    header += ["x_cmd_mm", "y_cmd_mm", "z_cmd_mm", "x_mm", "y_mm", "z_mm"]
    scale = np.array([180 / math.pi if revolute else 1e3 for _, revolute in
                      _joint_units(trace.robot)])
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for k in range(len(trace)):
            writer.writerow([f"{a['t'][k]:.6f}", *(f"{v:.0f}" for v in a["cmd"][k]),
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


def summarize(trace, *, moving_only=True):
    """Tracking figures of a run: per joint max/RMS error in counts and degrees; the
    Cartesian tracking error (tool point against the command of the same instant) and the
    path deviation (tool point against the nearest point of the commanded path, whenever
    it was commanded)."""
    a = trace.arrays()
    keep = a["t"] >= 0 if moving_only else np.ones(len(a["t"]), bool)
    err = a["cmd"][keep] - a["pos"][keep]
    counts_per_unit = np.array([j.counts_per_joint_unit for j in trace.robot.joints])
    unit_scale = np.array([180 / math.pi if revolute else 1e3 for _, revolute in
                           _joint_units(trace.robot)])
    cart = np.linalg.norm(a["xyz"][keep] - a["xyz_cmd"][keep], axis=1)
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
    deviation = path_deviation(a["xyz"][keep], a["xyz_cmd"][keep])
    return {
        "joints": joints,
        "max_cartesian_error_mm": float(cart.max()) if cart.size else 0.0,
        "rms_cartesian_error_mm": float(np.sqrt(np.mean(cart ** 2))) if cart.size else 0.0,
        "max_path_deviation_mm": float(deviation.max()) if deviation.size else 0.0,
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

    fig, ax = plt.subplots(figsize=(8, 3.5))
    for k, axis_name in enumerate("xyz"):
        ax.plot(t, a["xyz"][:, k] - a["xyz_cmd"][:, k], label=f"{axis_name} error", lw=1)
    ax.set_xlabel("time, s")
    ax.set_ylabel("tracking error, mm")
    ax.set_title(f"{title}: Cartesian tracking error")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save(fig, "error.png")
    return written
