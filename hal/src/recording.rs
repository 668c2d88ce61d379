//! MCAP session recordings.
