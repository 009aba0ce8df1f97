<?xml version="1.0"?>
<opencv_storage>
<isFound>1</isFound>
<corners type_id="opencv-matrix">
  <rows>3</rows>
  <cols>1</cols>
  <dt>"2f"</dt>
  <data>
    1.5e+01 2.0e+01 3.0e+01 2.0e+01 4.5e+01 2.0e+01</data></corners>
<items>
  <_>1</_>
  <_>2</_></items>
<empty/>
</opencv_storage>
