name: synthetic-edge-ori
description: random 3-PRR found by search whose maximum orientation error lies inside
  a box edge
eps: 0.003
legs:
- type: PRR
  base:
  - 0.39232
  - -0.078004
  guide:
  - -0.221034
  - 0.109594
  link_length: 0.35
  platform:
  - 0.091165
  - -0.041096
  mode: 1
- type: PRR
  base:
  - -0.157938
  - 0.367499
  guide:
  - 0.884585
  - -0.770599
  link_length: 0.35
  platform:
  - 0.043361
  - 0.09011
  mode: 1
- type: PRR
  base:
  - -0.093167
  - -0.388999
  guide:
  - -0.313596
  - -0.601576
  link_length: 0.35
  platform:
  - 0.096066
  - -0.027773
  mode: 1
workspace:
  type: disk
  center:
  - 0.0
  - 0.0
  radius: 0.1
orientations:
- 0.3447291006744885
