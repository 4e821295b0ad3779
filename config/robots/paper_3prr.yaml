# 3-PRR precision stage (Briot & Bonev, section IV.B; conventions in docs/designs.md).
# Leg angles alpha_i = 210, 330, 90 degrees; guides tangent to the 0.35 m circle at
# A_i = 0.35 m * e_i with direction u_i = t_i = (-sin alpha_i, cos alpha_i); slider
# B_i = A_i + q_i u_i [m]; C_i = P + R(phi) c_i with c_i = 0.1 m * e_i; |B_i C_i| = 0.4 m.
name: paper-3prr
description: "3-PRR precision stage: OA = 0.35 m, BC = 0.4 m, PC = 0.1 m, stroke 0.76 m, eps = 10 um"
eps: 1.0e-5                          # [m] on each q_i
legs:
  - type: PRR
    actuated: 0
    base: [-0.30310889132455353, -0.175]     # 0.35 m at 210 deg
    guide: [0.5, -0.8660254037844386]        # tangent at 210 deg
    link_length: 0.4
    platform: [-0.08660254037844387, -0.05]  # 0.1 m at 210 deg
    mode: -1
    joint_limits: [-0.4927, 0.2673]          # 0.76 m stroke [m]
  - type: PRR
    actuated: 0
    base: [0.30310889132455353, -0.175]      # 0.35 m at 330 deg
    guide: [0.5, 0.8660254037844386]         # tangent at 330 deg
    link_length: 0.4
    platform: [0.08660254037844387, -0.05]   # 0.1 m at 330 deg
    mode: -1
    joint_limits: [-0.4927, 0.2673]
  - type: PRR
    actuated: 0
    base: [0.0, 0.35]                        # 0.35 m at 90 deg
    guide: [-1.0, 0.0]                       # tangent at 90 deg
    link_length: 0.4
    platform: [0.0, 0.1]                     # 0.1 m at 90 deg
    mode: -1
    joint_limits: [-0.4927, 0.2673]
workspace:
  type: polygon                              # equilateral triangle inscribed in r = 0.3 m
  vertices:
    - [0.0, 0.3]
    - [-0.25980762113533157, -0.15]
    - [0.25980762113533157, -0.15]
orientations: [0.0, 0.17453292519943295]     # [rad]: 0 and 10 deg
analysis:
  method: auto
  edge_points: 21
