analysis:
  edge_points: 21
  method: auto
description: '3-PRR precision stage: OA = 0.35 m, BC = 0.4 m, PC = 0.1 m, stroke 0.76
  m, eps = 10 um'
eps: 1.0e-05
legs:
- actuated: 0
  base:
  - -0.20453449732646609
  - -0.11808804709000002
  guide:
  - 0.8176874316475738
  - -0.5756624567622889
  link_length: 0.580948799849
  mode: -1
  platform:
  - -0.1844164729847033
  - 0.06312179551845935
  type: PRR
- actuated: 0
  base:
  - 0.20453449732646603
  - -0.1180880470900001
  guide:
  - 0.08969459573731695
  - 0.9959693165431952
  link_length: 0.580948799849
  mode: -1
  platform:
  - 0.03754315804087899
  - -0.19127024824030942
  type: PRR
- actuated: 0
  base:
  - 1.446161488863304e-17
  - 0.23617609418
  guide:
  - -0.9073820273848903
  - -0.4203068597809061
  link_length: 0.580948799849
  mode: -1
  platform:
  - 0.14687331494382422
  - 0.12814845272184996
  type: PRR
name: paper-3prr
orientations:
- 0.0
- 0.17453292519943295
workspace:
  type: polygon
  vertices:
  - - 0.0
    - 0.3
  - - -0.25980762113533157
    - -0.15
  - - 0.25980762113533157
    - -0.15
