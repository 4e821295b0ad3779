"""Platform poses from active-joint readings (encoders, joint commands): the direct kinematics.

A stage controller knows its joints, often not the Cartesian pose. Given readings q (one per
leg, in leg order, SI: rad or m), :class:`JointPoseSolver` finds the pose X with F(X, q) = 0
that the robot is actually in, and :func:`check_joint_readings` says which readings cannot be
used before any solve (NaN, outside the joint limits).

Which of the direct kinematics' solutions: a 3-DOF planar parallel robot has several assembly
modes (up to 6 for a 3-PRR, 2 for the 3-RPR), and each leg has working modes. The design names
the working modes (each leg's ``mode``, the inverse-kinematics branch) but not the assembly
mode; the solver takes the assembly mode of the design's *home pose*: the centre of the
workspace's bounding box at the design's first orientation of interest, the pose about which
the design's workspace and maps are studied. A solution is accepted only when

- its assembly mode is the home pose's: det A has the sign it has at the home pose (det A
  changes sign only through a Type 2 singularity, where the analysis stops anyway), and
- its legs are in the design's working modes: the inverse kinematics of the solution, in those
  modes, gives back the readings (revolute joints modulo 2 pi).

The solve starts from the last accepted solution (a stream of readings moves little between
two messages: Newton converges in one or two steps, in the same modes); when there is none,
or Newton from it fails those checks (the first reading, a jump, a solution lost near a
singularity), it follows the joints from the home pose's joints to the readings by continuation
(:func:`.kinematics.direct_kinematics_continuation`), which keeps the home pose's assembly mode
along the way. When that fails too, the readings have no pose in the design's modes that the
solver can reach, and the caller reports that (``NO_CONVERGENCE``).
"""

from __future__ import annotations

import math

import numpy as np

from .design import RobotDesign
from .kinematics import (
    NEWTON_TOLERANCE,
    constraint_jacobians,
    det3,
    direct_kinematics_continuation,
    direct_kinematics_newton,
    inverse_kinematics,
)
from .results import Status

#: Largest difference between the readings and the inverse kinematics of the solution that
#: still counts as the same working modes [rad or m]: far above Newton's 1e-15, far below
#: any mode change (which moves a joint by a finite amount).
WORKING_MODE_TOLERANCE = 1e-8


def check_joint_readings(design: RobotDesign, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which readings can be solved, before any solve.

    Args:
        q: (..., 3) joint readings in leg order [rad or m per joint].
    Returns:
        status: (...) uint8, :class:`~.results.Status`: OK, INVALID (a NaN or infinite
        reading) or UNREACHABLE (a reading outside its joint's limits);
        leg: (...) int, the first leg concerned (-1 where OK).
    """
    q = np.asarray(q, dtype=float)
    finite = np.isfinite(q)
    lows = np.array([leg.joint_limits[0] for leg in design.legs])
    highs = np.array([leg.joint_limits[1] for leg in design.legs])
    with np.errstate(invalid="ignore"):
        inside = (q >= lows) & (q <= highs)
    status = np.full(q.shape[:-1], int(Status.OK), dtype=np.uint8)
    leg = np.full(q.shape[:-1], -1)
    outside = finite & ~inside
    for problem, code in ((outside, Status.UNREACHABLE), (~finite, Status.INVALID)):
        # INVALID last: a NaN anywhere in a reading outranks a limit elsewhere.
        rows = problem.any(axis=-1)
        status[rows] = int(code)
        leg[rows] = np.argmax(problem, axis=-1)[rows]
    return status, leg


def joint_reading_text(design: RobotDesign, status: int, leg: int, value: float) -> str:
    """The reason of a reading that :func:`check_joint_readings` refused."""
    if status == Status.INVALID:
        return f"joint {leg + 1} reading is {value} (NaN or infinite)"
    low, high = design.legs[leg].joint_limits
    unit = design.joint_units[leg]
    return (
        f"joint {leg + 1} reading {value:.9g} {unit} is outside its limits [{low:.6g}, {high:.6g}]"
    )


NO_POSE_TEXT = (
    "direct kinematics found no pose in the design's assembly and working modes for these "
    "joint readings (from the last pose nor from the home pose)"
)


class JointPoseSolver:
    """Direct kinematics of joint readings in the design's modes (see the module docstring).

    Attributes:
        home_pose: (3,) the home pose [m, m, rad]; home_joints: (3,) its joints;
        assembly_sign: sign of det A at the home pose (+1 or -1).

    Raises:
        ValueError: the home pose is unreachable or singular (det A = 0), so it names no
            assembly mode.
    """

    def __init__(self, design: RobotDesign) -> None:
        self.design = design
        lower, upper = design.workspace.bounds()
        centre = 0.5 * (np.asarray(lower, dtype=float) + np.asarray(upper, dtype=float))
        self.home_pose = np.array([centre[0], centre[1], design.orientations[0]])
        self.home_joints = inverse_kinematics(design, self.home_pose)
        if not np.all(np.isfinite(self.home_joints)):
            raise ValueError(
                f"{design.name}: the home pose {self.home_pose.tolist()} (workspace centre at the "
                "first orientation) is not reachable, so it names no assembly mode"
            )
        self.assembly_sign = float(np.sign(self._det(self.home_pose, self.home_joints)))
        if self.assembly_sign == 0.0:
            raise ValueError(f"{design.name}: the home pose is Type 2 singular (det A = 0)")
        self._revolute = ~np.array([leg.actuated_is_prismatic for leg in design.legs])
        self._platform = [tuple(float(v) for v in leg.platform) for leg in design.legs]
        self._scale = design.platform_scale
        self._residual_tolerance = 1e-12 * max(self._scale, 1.0) ** 2

    def _det(self, poses: np.ndarray, q: np.ndarray) -> np.ndarray:
        _, a_matrix, _ = constraint_jacobians(self.design, poses, q)
        return det3(a_matrix)

    def _joint_offset(self, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """q - reference, revolute joints wrapped into [-pi, pi)."""
        offset = q - reference
        wrapped = np.mod(offset + np.pi, 2.0 * np.pi) - np.pi
        return np.where(self._revolute, wrapped, offset)

    def accepted(self, poses: np.ndarray, q: np.ndarray, converged: np.ndarray) -> np.ndarray:
        """(...) mask: the solutions that Newton or continuation reported converged, in the home
        pose's assembly mode, with the legs in the design's working modes."""
        with np.errstate(invalid="ignore", over="ignore"):
            same_assembly = np.sign(self._det(poses, q)) == self.assembly_sign
            back = inverse_kinematics(self.design, poses)
            offset = np.abs(self._joint_offset(back, q)).max(axis=-1)
            same_working = offset <= WORKING_MODE_TOLERANCE
        return converged & same_assembly & same_working

    def solve(
        self, q: np.ndarray, start: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The poses of joint readings q (..., 3), from ``start`` (..., 3) or None.

        Returns:
            poses: (..., 3) [m, m, rad], NaN where not found; found: (...) bool.
        """
        q = np.asarray(q, dtype=float)
        shape = q.shape[:-1]
        q = q.reshape(-1, 3)
        poses = np.full(q.shape, np.nan)
        found = np.zeros(len(q), dtype=bool)
        if start is not None:
            start = np.broadcast_to(np.asarray(start, dtype=float), shape + (3,)).reshape(-1, 3)
            solved, converged = direct_kinematics_newton(self.design, q, start)
            found = self.accepted(solved, q, converged & np.all(np.isfinite(start), axis=-1))
            poses[found] = solved[found]
        retry = np.flatnonzero(~found)
        if retry.size:
            home = np.broadcast_to(self.home_pose, (retry.size, 3))
            home_q = np.broadcast_to(self.home_joints, (retry.size, 3))
            # Continuation ends at home_q + offset: q itself, up to whole turns of revolute joints.
            solved, converged = direct_kinematics_continuation(
                self.design, home_q, self._joint_offset(q[retry], home_q), home
            )
            good = self.accepted(solved, q[retry], converged)
            poses[retry[good]] = solved[good]
            found[retry[good]] = True
        return poses.reshape(shape + (3,)), found.reshape(shape)

    # ---------------------------------------------------------------- one reading, fast

    def solve_one(self, q, start=None) -> tuple[np.ndarray, bool]:
        """:meth:`solve` for one reading (3,) and start (3,) or None, at stream rates.

        Newton from ``start`` runs on Python floats (a few microseconds per iteration, where
        the array code pays tens for its small arrays); the same acceptance rule follows. The
        continuation from the home pose (the first reading, or after a failure) is the array
        code's.
        """
        q = [float(v) for v in q]
        if start is not None:
            # Far from a solution the iterates may overflow: then they are not accepted.
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                pose, converged = self._newton_one(q, [float(v) for v in start])
                accepted = converged and self._accepted_one(pose, q)
            if accepted:
                return np.array(pose), True
        poses, found = self.solve(np.array(q))
        return poses, bool(found)

    def _closure_one(self, pose, q):
        """F(X, q) and A = dF/dX at one pose, as lists of floats."""
        x, y, phi = pose
        cos, sin = math.cos(phi), math.sin(phi)
        residual, rows = [], []
        for leg, (px, py), q_i in zip(self.design.legs, self._platform, q, strict=True):
            lever_x, lever_y = cos * px - sin * py, sin * px + cos * py
            f, gx, gy, _ = leg.closure_terms(x + lever_x, y + lever_y, q_i)
            residual.append(float(f))
            rows.append((float(gx), float(gy), lever_x * float(gy) - lever_y * float(gx)))
        return residual, rows

    def _newton_one(self, q, start) -> tuple[list[float], bool]:
        """Newton from ``start``: the pose and whether it converged (the residual criterion of
        :func:`.kinematics.direct_kinematics_newton`)."""
        pose = list(start)
        for _ in range(30):
            residual, rows = self._closure_one(pose, q)
            step = _solve3(rows, residual)
            if step is None:
                return pose, False
            pose = [p - d for p, d in zip(pose, step, strict=True)]
            if not all(math.isfinite(v) for v in pose):
                return pose, False
            size = max(abs(step[0]), abs(step[1])) + self._scale * abs(step[2])
            if size <= NEWTON_TOLERANCE:
                break
        residual, _ = self._closure_one(pose, q)
        return pose, max(abs(v) for v in residual) <= self._residual_tolerance

    def _accepted_one(self, pose, q) -> bool:
        """:meth:`accepted` for one pose: the home pose's assembly mode, the working modes."""
        _, rows = self._closure_one(pose, q)
        if math.copysign(1.0, _det3(rows)) != self.assembly_sign:
            return False
        x, y, phi = pose
        cos, sin = math.cos(phi), math.sin(phi)
        for leg, (px, py), q_i, revolute in zip(
            self.design.legs, self._platform, q, self._revolute, strict=True
        ):
            point = np.array([x + cos * px - sin * py, y + sin * px + cos * py])
            offset = float(leg.inverse(point)) - q_i
            if revolute:
                offset = math.remainder(offset, 2.0 * math.pi)
            if not abs(offset) <= WORKING_MODE_TOLERANCE:  # NaN: the leg cannot reach
                return False
        return True


def _det3(m) -> float:
    return (
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    )


def _solve3(m, rhs) -> list[float] | None:
    """m x = rhs for a 3 x 3 list of rows, by Cramer's rule; None when m is singular."""
    det = _det3(m)
    if det == 0.0 or not math.isfinite(det):
        return None
    solution = []
    for column in range(3):
        replaced = [[rhs[row] if k == column else m[row][k] for k in range(3)] for row in range(3)]
        solution.append(_det3(replaced) / det)
    return solution
