"""TUM RGB-D trajectory files: one pose per line, `timestamp tx ty tz qx qy qz qw`.

`#` lines and blank lines are comments. Quaternions are Hamilton, scalar last (scipy's order),
camera-to-world; they are normalised on reading. Written values use Python's shortest
round-trip float repr, so a write/read cycle is exact.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import IO

import numpy as np
from scipy.spatial.transform import Rotation

from vista_edge.errors import InputError, OutputError
from vista_edge.geometry import se3
from vista_edge.trajectory import Trajectory

TUM_LAYOUT = "'timestamp tx ty tz qx qy qz qw'"
_COLUMNS = 8

PathOrHandle = str | Path | IO[str]


def read_tum(source: PathOrHandle) -> Trajectory:
    """Read a TUM trajectory from a path or a text handle; malformed rows raise `InputError`."""
    if isinstance(source, str | Path):
        path = Path(source)
        try:
            text = path.read_text(encoding="utf-8-sig")  # a byte-order mark (Windows editors) is no field
        except FileNotFoundError:
            raise InputError(f"trajectory file {path} does not exist: check the path") from None
        except (OSError, UnicodeDecodeError) as err:
            raise InputError(f"cannot read trajectory file {path} ({err}): pass a TUM text file") from None
        return _parse(text.splitlines(), str(path))
    return _parse(source.read().removeprefix("\ufeff").splitlines(), getattr(source, "name", "<stream>"))


def write_tum(trajectory: Trajectory, target: PathOrHandle) -> None:
    """Write `trajectory` as TUM text to a path or a text handle."""
    quat_xyzw = Rotation.from_matrix(trajectory.world_T_cam[:, :3, :3]).as_quat()
    rows = np.column_stack([trajectory.timestamps, trajectory.positions_xyz, quat_xyzw])
    text = "# timestamp tx ty tz qx qy qz qw\n" + "".join(" ".join(map(repr, row.tolist())) + "\n" for row in rows)
    if not isinstance(target, str | Path):
        target.write(text)
        return
    try:
        Path(target).write_text(text, encoding="utf-8")
    except OSError as err:
        raise OutputError(f"cannot write trajectory {target} ({err.strerror}): choose a writable path") from None


def _parse(lines: Iterable[str], name: str) -> Trajectory:
    rows: list[list[float]] = []
    line_numbers: list[int] = []
    for number, line in enumerate(lines, start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = stripped.split()
        if len(fields) != _COLUMNS:
            raise InputError(
                f"{name} line {number}: expected 8 space-separated numbers {TUM_LAYOUT}, got {len(fields)} fields"
            )
        try:
            values = [float(field) for field in fields]
        except ValueError:
            raise InputError(f"{name} line {number}: non-numeric field; TUM rows are {TUM_LAYOUT}") from None
        if not all(np.isfinite(values)):
            raise InputError(f"{name} line {number}: NaN or infinite value; TUM rows are {TUM_LAYOUT}")
        rows.append(values)
        line_numbers.append(number)
    if not rows:
        raise InputError(f"{name} holds no poses: expected lines {TUM_LAYOUT}")
    table = np.asarray(rows, dtype=np.float64)
    _check_rows(table, line_numbers, name)
    world_T_cam = se3.from_rotation_translation(Rotation.from_quat(table[:, 4:8]).as_matrix(), table[:, 1:4])
    return Trajectory(table[:, 0], world_T_cam)


def _check_rows(table: np.ndarray, line_numbers: list[int], name: str) -> None:
    norms = np.linalg.norm(table[:, 4:8], axis=1)
    bad_quat = np.flatnonzero(norms < 1e-9)
    if bad_quat.size:
        number = line_numbers[bad_quat[0]]
        raise InputError(f"{name} line {number}: zero quaternion; the last four numbers are qx qy qz qw of a rotation")
    not_increasing = np.flatnonzero(np.diff(table[:, 0]) <= 0)
    if not_increasing.size:
        number = line_numbers[not_increasing[0] + 1]
        raise InputError(f"{name} line {number}: timestamp does not increase; sort the poses by time, one per stamp")
