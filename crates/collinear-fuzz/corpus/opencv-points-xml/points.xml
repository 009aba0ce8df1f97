<?xml version="1.0"?>
<opencv_storage>
<!-- image points as OpenCV's calibration sample saves them -->
<nframes>2</nframes>
<image_width>640</image_width>
<image_height>480</image_height>
<board_width>2</board_width>
<board_height>2</board_height>
<image_names>
  "a b.png" "c.png"</image_names>
<image_points type_id="opencv-matrix">
  <rows>2</rows>
  <cols>4</cols>
  <dt>"2f"</dt>
  <data>
    10. 20. 30.5 20.25 10 40 30 40
    11 21 31 21 11 41 31 41</data></image_points>
</opencv_storage>
