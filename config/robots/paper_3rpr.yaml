# 3-RPR with actuated base revolute joints: the planar projection of PAMINSA (Briot & Bonev,
# section IV.A; conventions in docs/designs.md).
# Leg angles alpha_i = 210, 330, 90 degrees; A_i = 0.35 m * e_i, b_i = 0.1 m * e_i with
# e_i = (cos alpha_i, sin alpha_i). q_i = direction angle of A_i -> B_i [rad].
name: paper-3rpr
description: "3-RPR (actuated base revolute), PAMINSA projection: OA = 0.35 m, PB = 0.1 m, eps = 2e-4 rad"
eps: 2.0e-4                          # [rad] on each q_i
legs:
  - type: RPR
    actuated: 0
    base: [-0.30310889132455353, -0.175]     # 0.35 m at 210 deg
    platform: [-0.08660254037844387, -0.05]  # 0.1 m at 210 deg
    mode: 1
  - type: RPR
    actuated: 0
    base: [0.30310889132455353, -0.175]      # 0.35 m at 330 deg
    platform: [0.08660254037844387, -0.05]   # 0.1 m at 330 deg
    mode: 1
  - type: RPR
    actuated: 0
    base: [0.0, 0.35]                        # 0.35 m at 90 deg
    platform: [0.0, 0.1]                     # 0.1 m at 90 deg
    mode: 1
workspace:
  type: disk                                 # singularity-free usable workspace
  center: [0.0, 0.0]
  radius: 0.245                              # [m]; Type 2 circle is 0.25 m at phi = 0
orientations: [0.0, 0.17453292519943295]     # [rad]: 0 and 10 deg
analysis:
  method: auto
  edge_points: 21
