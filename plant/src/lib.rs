//! Simulated car: the time-domain model integrated in global coordinates.
