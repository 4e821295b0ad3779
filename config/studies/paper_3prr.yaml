# Design study on the paper's 3-PRR precision stage (Briot & Bonev, section IV.B).
# Which symmetric 3-PRR serves the paper's whole workspace -- the triangle inscribed in the
# 0.3 m circle, at phi = 0 and 10 deg -- with the lowest worst max position error, on the
# paper's footprint (base radius <= 0.35 m) and stroke (<= 0.76 m, window placed where each
# design needs it), with the paper's eps = 10 um? Run:
#   parerr study config/studies/paper_3prr.yaml --out out/study_paper_3prr
# Results and their verification: docs/studies.md.
name: paper-3prr-study
base: paper-3prr                    # eps = 1e-5 m, mode -1 legs, 120 deg apart
workspace:
  region:                           # equilateral triangle inscribed in r = 0.3 m [m]
    type: polygon
    vertices:
      - [0.0, 0.3]
      - [-0.25980762113533157, -0.15]
      - [0.25980762113533157, -0.15]
  orientations: [0.0, 0.17453292519943295]   # [rad]: 0 and 10 deg
  step: 0.005                       # [m]: 4625 nodes per orientation
analysis:
  method: auto
joints:
  window: placed
  max_stroke: 0.76                  # [m], the paper's stroke
parameters:                         # family parameters: all three legs 120 deg apart [m, rad]
  - family: base_radius             # OA_i
    range: [0.20, 0.35]
  - family: platform_radius         # PC_i
    range: [0.04, 0.20]
  - family: link_length             # B_iC_i
    range: [0.30, 0.70]
  - family: guide_angle             # guide turned from the tangent [rad], +-30 deg
    range: [-0.5235987755982988, 0.5235987755982988]
  - family: platform_angle          # C_i turned from A_i's direction [rad], +-60 deg
    range: [-1.0471975511965976, 1.0471975511965976]
objective: worst_position_error
constraints:
  min_fraction_ok: 1.0              # every node OK: reachable, not singular
search:
  strategy: optimize                # differential evolution, one design per Dask task
  popsize: 12                       # 60 designs per generation
  maxiter: 60
  tol: 0.001
  seed: 1
  include_base: true                # score the paper design too (it seeds the population)
