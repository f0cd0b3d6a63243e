"""Per-step flight recordings: CSV or NPZ with named columns.

Columns: time (s); x, y, z (fuselage position, m); qw, qx, qy, qz (fuselage
orientation); vx, vy, vz (fuselage linear velocity, world, m/s); wx, wy, wz
(fuselage angular velocity, body axes, rad/s); then per wing joint
`<joint>` (angle relative to neutral, rad) and `<joint>_target` (servo
target); energy (J, NaN unless the model enables energy). Row 0 is the start.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..files import atomic_open
from .develop import Creature
from .flight import Flight


def recording_table(creature: Creature, flight: Flight) -> tuple[list[str], np.ndarray]:
    """The column names and the (T, columns) table of a flight of `creature`."""
    m = creature.model
    joints = m.actuator_trnid[:, 0]
    cols = ["time", "x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz"]
    data = [flight.time[:, None], flight.qpos[:, :7], flight.qvel[:, :6]]
    cols += list(creature.joint_names)
    data.append(flight.qpos[:, m.jnt_qposadr[joints]])
    cols += [f"{n}_target" for n in creature.joint_names]
    data.append(flight.joint_target)
    energy = flight.energy if m.opt.enableflags & 2 else np.full(flight.rows, np.nan)
    cols.append("energy")
    data.append(energy[:, None])
    return cols, np.hstack(data)


def save_recording(path: str | Path, creature: Creature, flight: Flight) -> None:
    """`flight` as a table in a .npz (columns, data) or .csv file (written atomically)."""
    cols, table = recording_table(creature, flight)
    p = Path(path)
    if p.suffix.lower() == ".npz":
        with atomic_open(p, "wb") as f:
            np.savez(f, columns=np.array(cols), data=table)
    else:
        with atomic_open(p, "w") as f:
            np.savetxt(f, table, delimiter=",", header=",".join(cols), comments="",
                       fmt="%.10g")


def load_recording(path: str | Path) -> tuple[list[str], np.ndarray]:
    p = Path(path)
    if p.suffix.lower() == ".npz":
        with np.load(p, allow_pickle=False) as z:
            return [str(c) for c in z["columns"]], z["data"]
    with open(p) as f:
        cols = f.readline().strip().split(",")
    return cols, np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
