//! Evaluation: the paper's table over replay runs ([`table`], [`report`], [`figure`]), the
//! fusion's trajectory scoring ([`fusion`]), the local model on the simulated test split
//! ([`local`]), the segment solver on noisy validation clips ([`solve`]) and the Allan deviation
//! of IMU recordings ([`allan`]).
pub mod allan;
pub mod figure;
pub mod fusion;
pub mod local;
pub mod report;
pub mod solve;
pub mod table;
