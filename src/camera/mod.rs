//! The OCam/Scaramuzza fisheye camera model.
