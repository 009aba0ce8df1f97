//! Undistortion and rectification: new camera matrices, pixel maps, and resampling.
