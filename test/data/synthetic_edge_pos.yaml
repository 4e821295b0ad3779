name: synthetic-edge-pos
description: random 3-PRR found by search whose maximum position error lies inside
  a box edge
eps: 0.003
legs:
- type: PRR
  base:
  - 0.391743
  - -0.080853
  guide:
  - 0.378218
  - 1.447207
  link_length: 0.35
  platform:
  - 0.086465
  - 0.050238
  mode: -1
- type: PRR
  base:
  - -0.3633
  - 0.167371
  guide:
  - -0.238881
  - 0.082598
  link_length: 0.35
  platform:
  - -0.092478
  - -0.03805
  mode: -1
- type: PRR
  base:
  - 0.309691
  - -0.253163
  guide:
  - 0.521065
  - 1.325067
  link_length: 0.35
  platform:
  - 0.058769
  - -0.080909
  mode: -1
workspace:
  type: disk
  center:
  - 0.0
  - 0.0
  radius: 0.1
orientations:
- -0.1988790639050516
