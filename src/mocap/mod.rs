//! Real motion capture to 15-joint trajectories.
