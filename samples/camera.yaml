image_width: 640
image_height: 480
camera_name: sample_camera
camera_matrix:
  rows: 3
  cols: 3
  data:
  - 560.0
  - 0.0
  - 322.0
  - 0.0
  - 558.0
  - 238.0
  - 0.0
  - 0.0
  - 1.0
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data:
  - -0.12
  - 0.03
  - 0.0005
  - -0.0004
  - 0.0
rectification_matrix:
  rows: 3
  cols: 3
  data:
  - 1.0
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
  - 0.0
  - 0.0
  - 1.0
projection_matrix:
  rows: 3
  cols: 4
  data:
  - 560.0
  - 0.0
  - 322.0
  - 0.0
  - 0.0
  - 558.0
  - 238.0
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
