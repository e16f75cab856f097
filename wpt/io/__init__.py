"""Files: EXR/PNG images, and wpt's disk cache."""
