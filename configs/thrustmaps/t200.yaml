# A Blue Robotics T200-like thrust curve at 16 V: shaped like the published one (about 5.25 kgf
# forward and 4.07 kgf reverse at 1900 / 1100 us, a dead band of 1464-1536 us), not a copy of
# the measured data. Use a curve measured on your own thruster for real work.
# Rows: [thrust N, ESC pulse width us, shaft speed rpm], sorted by thrust; the two rows of zero
# thrust are the edges of the dead band. See nodes/bridge/thrustmap.py.
name: t200-16v
neutral: {pwm: 1500, rpm: 0}
table:
  - [-39.91, 1100, -3500]
  - [-34.30, 1130, -3249]
  - [-29.09, 1160, -2997]
  - [-24.28, 1190, -2743]
  - [-19.88, 1220, -2488]
  - [-15.89, 1250, -2232]
  - [-12.31, 1280, -1974]
  - [ -9.15, 1310, -1713]
  - [ -6.42, 1340, -1450]
  - [ -4.14, 1370, -1184]
  - [ -2.30, 1400,  -914]
  - [ -0.93, 1430,  -637]
  - [  0.00, 1464,  -300]
  - [  0.00, 1536,   300]
  - [  1.21, 1570,   663]
  - [  2.97, 1600,   962]
  - [  5.34, 1630,  1253]
  - [  8.29, 1660,  1540]
  - [ 11.80, 1690,  1824]
  - [ 15.88, 1720,  2104]
  - [ 20.49, 1750,  2383]
  - [ 25.64, 1780,  2659]
  - [ 31.32, 1810,  2934]
  - [ 37.53, 1840,  3207]
  - [ 44.25, 1870,  3479]
  - [ 51.48, 1900,  3750]
