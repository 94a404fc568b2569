//! host-trainer: the cloud of the paper.
