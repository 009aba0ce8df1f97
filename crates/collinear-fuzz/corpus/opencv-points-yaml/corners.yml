%YAML:1.0
---
isFound: 1
corners: !!opencv-matrix
   rows: 4
   cols: 1
   dt: "2f"
   data: [ 1.5e+01, 2.0e+01, 3.0e+01, 2.0e+01,
       1.5e+01, 4.0e+01, 3.0e+01, 4.0e+01 ]
