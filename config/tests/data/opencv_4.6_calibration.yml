%YAML:1.0
---
calibration_time: "Thu Jan  1 00:00:00 2026"
nr_of_frames: 25
image_width: 1920
image_height: 1080
board_width: 9
board_height: 6
square_size: 2.5000000000000001e-02
flags: 0
fisheye_model: 0
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1450., 0., 9.5950000000000000e+02, 0., 1.4512500000000000e+03,
       5.3950000000000000e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ 5.0000000000000003e-02, -2.0000000000000000e-02,
       1.0000000000000000e-03, -5.0000000000000001e-04, 0. ]
avg_reprojection_error: 3.1000000000000000e-01
per_view_reprojection_errors: !!opencv-matrix
   rows: 2
   cols: 1
   dt: f
   data: [ 3.00000012e-01, 3.19999993e-01 ]
