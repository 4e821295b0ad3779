"""Why the 3-RPR's rim band needs joint sub-boxes, and what would not (a measurement, not a
bench target; docs/certified-bound.md, "Limits, measured").

Krawczyk's test contracts only where the preconditioned Jacobian stays near I over the error
set. At a pose of paper-3rpr 5 mm from its singular circle (the worst pose certify finds, r =
0.245 m), this prints, for each corner of the joint box, the error and the row sums of
|I - Y M(p + d)| at the actual solution p + d, for two ways of writing the same equations:

- the inverse-kinematics form g(p) = q that ``accuracy/cell_bounds.py`` uses (M = dg/dp,
  Y = its inverse at the nominal pose);
- the closure form F(p, q) = 0 (M = A = dF/dp, Y = A^-1 at the nominal pose), whose A, for
  this robot, depends on the joint angles and phi only, not on x, y.

Beside the row sums (which mix m and rad), the spectral radius of |I - Y M|: the test can
contract with some box shape D (|I - Y M| D < D) only where it is below 1. Point values: no
interval enclosure can do better than these, and a plain one does far worse (docs/
certified-bound.md, "Limits, measured": the closure form needs its mean-value form to
contract).

    .venv-jazzy/bin/python bench/contraction_forms.py
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from parerr_ros.accuracy import kinematics, load_design  # noqa: E402

#: certify's worst pose of paper-3rpr over the disk r = 0.245 m, phi in [0, 10 deg] [m, m, rad]
WORST_POSE = np.array([0.2128955929660722, 0.12124547222731466, 0.01090830782496456])


def main() -> int:
    design = load_design("paper-3rpr")
    nominal = WORST_POSE
    q0 = kinematics.inverse_kinematics(design, nominal[None])[0]
    _, a0, b0 = kinematics.constraint_jacobians(design, nominal[None], q0[None])
    jacobian = kinematics.forward_jacobian(a0[0], b0[0])  # dX/dq = (dg/dp)^-1
    closure_inverse = np.linalg.inv(a0[0])
    print(f"paper-3rpr at x, y, phi = {nominal.tolist()} (r = {np.hypot(*nominal[:2]):.6f} m)")
    print(
        "corner    error [um]  dphi [rad]   rows of |I - Y dg/dp|   rows of |I - A0^-1 A|"
        "   spectral radius: g form, closure form"
    )
    for signs in itertools.product((-1.0, 1.0), repeat=3):
        dq = np.array(signs) * design.eps
        start = nominal + jacobian @ dq
        solved, _ = kinematics.direct_kinematics_newton(design, (q0 + dq)[None], start[None])
        _, a1, b1 = kinematics.constraint_jacobians(design, solved, (q0 + dq)[None])
        inverse_form = -(a1[0] / b1[0][:, None])  # dg/dp = -B^-1 A
        magnitude_g = np.abs(np.eye(3) - jacobian @ inverse_form)
        magnitude_f = np.abs(np.eye(3) - closure_inverse @ a1[0])
        rows_g, rows_f = magnitude_g.sum(axis=1), magnitude_f.sum(axis=1)
        radius_g, radius_f = (
            np.abs(np.linalg.eigvals(m)).max() for m in (magnitude_g, magnitude_f)
        )
        error = solved[0] - nominal
        print(
            f"{''.join('+' if s > 0 else '-' for s in signs)}  {np.hypot(*error[:2]) * 1e6:12.1f}"
            f"  {error[2]:+10.5f}   {np.array2string(rows_g, precision=3):22s}"
            f"  {np.array2string(rows_f, precision=3):22s}   {radius_g:.3f}, {radius_f:.3f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
