%YAML:1.0
---
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 3.0245305983229298e+02, 0., 4.9664001463163459e+02, 0.,
       3.2074618594392325e+02, 3.3119980984361649e+02, 0., 0., 1. ]
dist_coeffs: !!opencv-matrix
   rows: 4
   cols: 1
   dt: d
   data: [ -4.3e-02, 2.1e-02, -1.2e-02, 1.5e-03 ]
resolution: !!opencv-matrix
   rows: 2
   cols: 1
   dt: i
   data: [ 960, 640 ]
scale_xy: !!opencv-matrix
   rows: 2
   cols: 1
   dt: f
   data: [ 6.99999988e-01, 8.00000012e-01 ]
shift_xy: !!opencv-matrix
   rows: 2
   cols: 1
   dt: f
   data: [ -150., -100. ]
project_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ -0.5, -1.2, 480.0, 0.01, -1.8, 560.0, 0., -0.002, 1. ]
