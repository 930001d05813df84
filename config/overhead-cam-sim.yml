%YAML:1.0
---
image_width: 1280
image_height: 720
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1.0002738543443874e+03, 0., 6.4334899079148295e+02, 0.,
       1.0017957777979206e+03, 3.5727142623405121e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -8.8360892284055470e-02, 1.5378813898047449e-02,
       5.1761886367644196e-04, -5.0434014678172050e-04,
       1.3424530665175658e-02 ]
avg_reprojection_error: 1.0499642148105322e-01
info: overhead-cam calibrate from 24 views of /tmp/views
