//! host-trainer: the cloud of the paper.
pub mod bench;
pub mod learner;
pub mod learners;
pub mod nets;
pub mod replay;
