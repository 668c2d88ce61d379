//! The pose CSV of the evaluation contract.
