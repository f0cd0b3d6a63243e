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

from .develop import Creature


def recording_table(creature: Creature, rec: dict[str, np.ndarray]) -> tuple[list[str], np.ndarray]:
    qpos, qvel, target = rec["qpos"], rec["qvel"], rec["target"]
    m = creature.model
    joints = m.actuator_trnid[:, 0]
    cols = ["time", "x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz"]
    data = [rec["time"][:, None], qpos[:, :7], qvel[:, :6]]
    cols += list(creature.joint_names)
    data.append(qpos[:, m.jnt_qposadr[joints]])
    cols += [f"{n}_target" for n in creature.joint_names]
    data.append(target)
    energy = rec["energy"] if m.opt.enableflags & 2 else np.full(len(rec["time"]), np.nan)
    cols.append("energy")
    data.append(energy[:, None])
    return cols, np.hstack(data)


def save_recording(path: str | Path, creature: Creature, rec: dict[str, np.ndarray]) -> None:
    cols, table = recording_table(creature, rec)
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    if p.suffix.lower() == ".npz":
        with open(tmp, "wb") as f:
            np.savez(f, columns=np.array(cols), data=table)
    else:
        np.savetxt(tmp, table, delimiter=",", header=",".join(cols), comments="", fmt="%.10g")
    tmp.replace(p)


def load_recording(path: str | Path) -> tuple[list[str], np.ndarray]:
    p = Path(path)
    if p.suffix.lower() == ".npz":
        with np.load(p, allow_pickle=False) as z:
            return [str(c) for c in z["columns"]], z["data"]
    with open(p) as f:
        cols = f.readline().strip().split(",")
    return cols, np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
