//! Exports of a calibration to other tools' formats (OpenCV YAML, COLMAP, mrcal, Kalibr) and readers for them.
