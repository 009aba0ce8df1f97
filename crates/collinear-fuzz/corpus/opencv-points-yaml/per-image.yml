%YAML:1.0
# one N x 2 matrix per image
img_a: !!opencv-matrix
   rows: 2
   cols: 2
   dt: d
   data:
     - 10.0
     - 20.0
     - 30.0
     - 20.0
img_b: !!opencv-matrix
   rows: 1
   cols: 2
   dt: d
   data: [ 5, 6 ]
note: 'ignored'
