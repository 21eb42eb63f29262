# The world of the worked numbers in docs/domain.md ("Worked numbers"): four POIs near the corners of a
# 30 x 30 world, radius 3, and six rovers starting in the middle.
world: [30, 30]
pois:
  - {x: 6, y: 6, value: 5}
  - {x: 24, y: 6, value: 10}
  - {x: 24, y: 24, value: 3}
  - {x: 6, y: 24, value: 8}
rovers: [[14, 14], [15, 14], [16, 14], [14, 16], [15, 16], [16, 16]]
